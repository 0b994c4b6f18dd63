"""Registering a whole scene: odometry for the poses, then loop closures for the graph."""

from __future__ import annotations

import numpy as np

from fact.geometry import random_perturbation
from fact.io.scene import Scene
from fact.mapping.odometry import estimate_odometry, odometry_edges_from
from fact.mapping.posegraph import loop_candidates, register_loops


def register_scene(
    scene: Scene,
    *,
    method: str = "icp_p2l",
    loops: bool = True,
    loop_method: str = "gicp",
    loop_radius_m: float = 8.0,
    loop_min_gap: int = 30,
    oracle_loops: bool = False,
    oracle_noise: tuple[float, float] = (0.03, 0.5),
    seed: int = 0,
    progress: bool = True,
) -> Scene:
    """Replace the scene's estimated poses and graph by odometry (+ loop closures) from its scans.

    Loop candidates come from the estimated positions. With ``oracle_loops`` (simulated scenes only) they
    come from the ground truth instead, as from a place recogniser, and each registration starts from the
    true relative pose perturbed by up to ``oracle_noise`` = (radians, metres); the registration itself is
    real, so loop edges can still be wrong where the geometry is degenerate.
    """
    start = scene.gt_poses[0] if scene.gt_poses is not None else scene.poses[0]
    poses, results = estimate_odometry(scene.scans, scene.sensor, method, start_pose=start, progress=progress)
    edges = odometry_edges_from(results)
    if loops:
        if oracle_loops and scene.gt_poses is not None:
            rng = np.random.default_rng(seed)
            ref = scene.gt_poses
            guess = np.stack([T @ random_perturbation(*oracle_noise, rng) for T in ref])
        else:
            ref = guess = poses
        pairs = loop_candidates(ref, radius_m=loop_radius_m, min_index_gap=loop_min_gap)
        edges += register_loops(scene.scans, guess, pairs, loop_method, sensor=scene.sensor, progress=progress)
    scene.poses, scene.edges = poses, edges
    scene.validate()
    return scene
