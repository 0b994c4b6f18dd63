"""Injected errors: every edge of an evaluation graph the ground truth off by an error of a drawn class, and
errors of every class around one trusted transform (fact probe, fact adapt)."""

from __future__ import annotations

import numpy as np

from fact.errors import FactError
from fact.geometry import N_CLASSES, eps_in_class, epsilon, perturbation_for_epsilon, relative
from fact.io.scene import Edge, Scene
from fact.mapping.posegraph import loop_candidates, rechain


def perturbed_graph(
    scene: Scene, *, loops: bool = False, loop_radius_m: float = 8.0, loop_min_gap: int = 30, seed: int = 0
) -> Scene:
    """Replace the estimate by the ground truth with an error of every class on each edge (an evaluation set).

    Each edge's class is drawn uniformly and its epsilon inside the class (``eps_in_class``), about a random
    rotation axis and translation direction; the poses are chained from the odometry edges, as a poses file
    with these errors would give them. Loop edges (ground-truth candidates) get their own errors.
    """
    if scene.gt_poses is None:
        raise FactError(f"scene {scene.name}: an evaluation set with injected errors needs ground-truth poses")
    gt, rng = scene.gt_poses, np.random.default_rng(seed)

    def edge(i: int, j: int, kind: str) -> Edge:
        eps = eps_in_class(int(rng.integers(N_CLASSES)), rng)
        T_true = relative(gt[i], gt[j])
        return Edge(i, j, T_true @ perturbation_for_epsilon(scene.scans[j].points, eps, rng), kind)

    edges = [edge(k, k + 1, "odometry") for k in range(len(gt) - 1)]
    if loops:
        edges += [
            edge(i, j, "loop") for i, j in loop_candidates(gt, radius_m=loop_radius_m, min_index_gap=loop_min_gap)
        ]
    scene.poses, scene.edges = rechain(gt, edges), edges
    scene.validate()
    return scene


def scan_returns(points: np.ndarray) -> np.ndarray:
    """A scan's returns (points at the sensor origin, no-return markers some drivers write, left out): what
    epsilon is measured over."""
    p = np.asarray(points, np.float64)[:, :3]
    return p[np.linalg.norm(p, axis=1) > 0]


def errors_around(
    T: np.ndarray, returns: np.ndarray, per_class: int, rng: np.random.Generator
) -> list[tuple[np.ndarray, float]]:
    """``per_class`` estimates of every class off the trusted T (class by class; an epsilon drawn inside the class,
    a random rotation axis and translation direction), each with its epsilon over the source's ``returns``."""
    out = []
    for k in [k for k in range(N_CLASSES) for _ in range(per_class)]:
        T_est = T @ perturbation_for_epsilon(returns, eps_in_class(k, rng), rng)
        out.append((T_est, epsilon(returns, T, T_est)))
    return out
