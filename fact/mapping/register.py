"""Registering a whole scene: odometry for the poses, then loop closures for the graph, and the poses optimised
with them.

Nothing here reads the scene's ground truth. Loop candidates are the pairs that the odometry puts close
together and that also look like one place (fact.mapping.place), registered from the odometry's relative
pose; and, for scans that drift has carried away from their revisit, the place recogniser's own matches,
registered from its yaw (a coarse wide stage first, the translation being unknown). Candidates at a scan
that leaves a translation unconstrained (a corridor, an open road: fact.mapping.degeneracy) are dropped:
there a registration keeps whatever the guess says along that axis, and the guess is what drifted.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from tqdm import tqdm

from fact.geometry import from_xyz_rpy, relative
from fact.io.deskewing import deskew_times
from fact.io.scene import Edge, Scan, Scene
from fact.mapping.degeneracy import translation_constraint
from fact.mapping.odometry import deskew_scans, estimate_odometry, odometry_edges_from
from fact.mapping.place import MAX_DISTANCE, PlaceMatch, place_matches, scan_contexts, shift_distance
from fact.mapping.posegraph import loop_candidates, optimise_pose_graph, register_loops
from fact.mapping.registration import COARSE, COARSE_FIRST_MAX_CORR, RegMethod, crop_range, register
from fact.sensors import SensorModel


def _place_loops(
    scans: Sequence[Scan], sensor: SensorModel | None, matches: list[PlaceMatch], method: RegMethod, progress: bool
) -> list[Edge]:
    """Loop edges of place matches: a coarse GICP from the match's yaw, then the loop registration."""
    edges, wide = [], {**COARSE, "max_corr": COARSE_FIRST_MAX_CORR, "information": "small_gicp"}
    for m in tqdm(matches, desc=f"place loops ({method})", unit="pair", disable=not progress):
        src, tgt = (crop_range(scans[k].points, sensor) for k in (m.j, m.i))
        guess = np.tile(np.eye(4), (len(scans), 1, 1))
        guess[m.j] = register(src, tgt, from_xyz_rpy(0, 0, 0, 0, 0, m.yaw), "gicp", **wide).T
        edges += register_loops(scans, guess, [(m.i, m.j)], method, sensor=sensor, progress=False)
    return edges


def _weak_scans(scans: Sequence[Scan], which: set[int]) -> set[int]:
    """Those of the scans that leave a translation unconstrained (fact.mapping.degeneracy)."""
    return {k for k in which if translation_constraint(scans[k].points).weak}


def loop_edges(
    scans: Sequence[Scan],
    sensor: SensorModel | None,
    poses: np.ndarray,
    *,
    radius_m: float = 8.0,
    min_gap: int = 30,
    method: RegMethod = "gicp",
    place_recognition: bool = True,
    progress: bool = True,
) -> list[Edge]:
    """Registered loop closures of a sequence with estimated poses, sorted by (source, target).

    Candidates: pairs at least ``min_gap`` scans apart that the poses put within ``radius_m`` (at most one
    per later scan); with ``place_recognition``, only those that also look like one place, and for the
    other scans the place recogniser's matches; none at a weakly constrained scan.
    """
    pairs = loop_candidates(poses, radius_m=radius_m, min_index_gap=min_gap)
    matches = []
    if place_recognition:
        descs = scan_contexts(scans)
        pairs = [(i, j) for i, j in pairs if shift_distance(descs[i], descs[j])[0] <= MAX_DISTANCE]
        steps = [np.linalg.norm(relative(a, b)[:3, 3]) for a, b in zip(poses[:-1], poses[1:])]
        near = {j for _, j in pairs}
        matches = [m for m in place_matches(descs, np.cumsum([0.0, *steps]), min_gap) if m.j not in near]
    weak = _weak_scans(scans, {k for p in pairs for k in p} | {k for m in matches for k in (m.i, m.j)})
    pairs = [(i, j) for i, j in pairs if not weak & {i, j}]
    matches = [m for m in matches if not weak & {m.i, m.j}]
    edges = register_loops(scans, poses, pairs, method, sensor=sensor, progress=progress)
    edges += _place_loops(scans, sensor, matches, method, progress)
    return sorted(edges, key=lambda e: (e.source, e.target))


def scene_odometry(scene: Scene, method: str = "gicp", deskew: bool = False, progress: bool = True):
    """(scans, poses, registrations) of the scene's odometry, from its first estimated pose. With ``deskew``,
    scans with per-point times are deskewed as it goes (the constant-velocity prediction) and handed back
    deskewed by the motion the estimated poses imply (fact.mapping.odometry.deskew_scans); else as they were."""
    times = None
    if deskew and any(s.times is not None for s in scene.scans):
        times = deskew_times(scene.sensor, len(scene), scene.timestamps)
    poses, results = estimate_odometry(scene.scans, scene.sensor, method, start_pose=scene.poses[0], times=times,
                                       progress=progress)  # fmt: skip
    scans = deskew_scans(scene.scans, poses, times) if times is not None else scene.scans
    return scans, poses, results


def register_scene(
    scene: Scene,
    *,
    method: str = "icp_p2l",
    loops: bool = True,
    loop_method: RegMethod = "gicp",
    loop_radius_m: float = 8.0,
    loop_min_gap: int = 30,
    place_recognition: bool = True,
    deskew: bool = False,
    progress: bool = True,
) -> Scene:
    """Replace the scene's estimated poses and graph by odometry (+ loop closures, see loop_edges) from its
    scans; with loop closures the poses are the graph's optimum (fact.mapping.posegraph.optimise_pose_graph,
    the first pose held), as a SLAM back end delivers its map. The odometry starts at the scene's first
    estimated pose; the ground truth (if any) is never read.

    With ``deskew``, scans with per-point times are deskewed as a mapping pipeline does: each by the odometry's
    constant-velocity prediction before it is registered, and the scene keeps them deskewed by the motion its
    estimated poses imply (fact.mapping.odometry.deskew_scans); the loops are registered on those.
    """
    scans, poses, results = scene_odometry(scene, method, deskew, progress)
    scene.scans = scans
    edges = odometry_edges_from(results)
    if loops:
        edges += loop_edges(
            scene.scans, scene.sensor, poses, radius_m=loop_radius_m, min_gap=loop_min_gap, method=loop_method,
            place_recognition=place_recognition, progress=progress,
        )  # fmt: skip
    if any(e.kind == "loop" for e in edges):  # the map a SLAM back end delivers: the graph's optimum
        poses = optimise_pose_graph(poses, edges, fixed=(0,))
    scene.poses, scene.edges = poses, edges
    scene.validate()
    return scene
