"""The pose graph: loop-closure candidates and edges, gtsam optimisation, and re-chaining along odometry.

gtsam's Pose3 tangent is rotation-first ``[rx ry rz tx ty tz]`` and ``BetweenFactorPose3`` measures its
error as ``Logmap(T_i_j^-1 T_i^-1 T_j)``, i.e. in the source frame (right perturbation): the convention of
``Edge.information`` and ``RegResult.information``, so informations go in unchanged (tests/test_posegraph.py).

Loop closures pass through a robust kernel (Cauchy by default), odometry is Gaussian, expert (hard) edges
are Gaussian and ``hard_scale`` times stiffer: one wrong loop then no longer bends the map
(tests/test_graph_robust.py).
"""

from __future__ import annotations

from collections import defaultdict, deque
from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import Literal

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree
from tqdm import tqdm

from fact.errors import FactError
from fact.geometry import invert, relative
from fact.io.scene import Edge, EdgeKind, Scan
from fact.mapping.registration import RegMethod, crop_range, register
from fact.sensors import SensorModel

# Loops whose fitness (fraction of source points with a target neighbour within the method's max_corr)
# falls below this are rejected. It only catches gross failures (no overlap, divergence): ground planes
# keep fitness high even for badly wrong alignments, and judging edges is the classifier's job.
MIN_LOOP_FITNESS = 0.3

# The common scale of the informations: one factor for all edges (their ratios are the registrations'),
# chosen so that the median edge's translation information is 1/EDGE_SIGMA_M^2 per axis, i.e. the median
# edge is taken to be good to EDGE_SIGMA_M. That makes whitened errors comparable to a kernel scale:
# registration informations (fact.mapping.registration.pair_information) count correspondences as
# independent and are over-confident in absolute terms, a user's g2o file has any scale.
EDGE_SIGMA_M = 0.05
# Loops are robust: Cauchy rho(e) = c^2/2 log(1 + e^2/c^2) on the whitened error e of the whole 6-vector
# (gtsam's Block reweighting), c = LOOP_KERNEL_SCALE, i.e. 3 EDGE_SIGMA_M = 15 cm on a median loop. Beyond
# that a loop's pull falls as 1/e: 5 m off (e ~ 100) it pulls ~1000x less than as a Gaussian, ~30x less
# than a Gaussian loop 15 cm off. Huber (linear beyond c) bounds the pull but does not let it fall. The
# price: odometry much worse than EDGE_SIGMA_M says (a heading bias of ~1 deg per edge over a hundred
# edges) makes correct loops look wrong too, and they stay partly open.
LOOP_KERNEL_SCALE = 3.0
RobustKernel = Literal["cauchy", "huber", "none"]


def loop_candidates(
    poses: np.ndarray, radius_m: float = 10.0, min_index_gap: int = 50, max_per_scan: int = 1
) -> list[tuple[int, int]]:
    """Pairs (i, j), i < j, whose sensor positions lie within radius_m and indices at least min_index_gap apart.

    Each later scan j keeps its ``max_per_scan`` nearest earlier partners; sorted by (j, i).
    """
    pos = np.asarray(poses)[:, :3, 3]
    partners: dict[int, list[int]] = defaultdict(list)
    for i, j in cKDTree(pos).query_pairs(radius_m):
        i, j = min(i, j), max(i, j)
        if j - i >= min_index_gap:
            partners[j].append(i)
    out = []
    for j in sorted(partners):
        near = sorted(partners[j], key=lambda i: (np.linalg.norm(pos[i] - pos[j]), i))[:max_per_scan]
        out.extend((i, j) for i in sorted(near))
    return out


def register_loops(
    scans: Sequence[Scan],
    poses: np.ndarray,
    pairs: Iterable[tuple[int, int]],
    method: RegMethod = "gicp",
    *,
    sensor: SensorModel | None = None,
    min_fitness: float = MIN_LOOP_FITNESS,
    max_correction_m: float | None = None,
    progress: bool = True,
    **reg_kw,
) -> list[Edge]:
    """Loop edges for the pairs that register well, starting from the poses' relative transform.

    A pair is dropped when its fitness is below ``min_fitness`` or when the registration moved the source
    more than ``max_correction_m`` from the initial guess (no limit by default).
    """
    pairs = list(pairs)
    edges = []
    for i, j in tqdm(pairs, desc=f"loops ({method})", unit="pair", disable=not progress):
        guess = relative(poses[i], poses[j])
        res = register(
            crop_range(scans[j].points, sensor), crop_range(scans[i].points, sensor), guess, method, **reg_kw
        )
        correction = np.linalg.norm((invert(guess) @ res.T)[:3, 3])
        if res.fitness < min_fitness or (max_correction_m is not None and correction > max_correction_m):
            continue
        edges.append(Edge(i, j, res.T, "loop", res.information))
    return edges


def _components(n: int, edges: Sequence[Edge]) -> np.ndarray:
    rows = [e.target for e in edges]
    cols = [e.source for e in edges]
    graph = coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n))
    return connected_components(graph, directed=False)[1]


def _anchors(n: int, edges: Sequence[Edge], fixed: Collection[int]) -> list[int]:
    """The fixed poses plus the lowest-index pose of every component that holds none of them."""
    labels = _components(n, edges)
    anchored = {labels[k] for k in fixed}
    anchors = list(fixed)
    for k in range(n):
        if labels[k] not in anchored:
            anchored.add(labels[k])
            anchors.append(k)
    return anchors


def _positive_definite(info: np.ndarray) -> np.ndarray:
    info = 0.5 * (info + info.T)
    w, V = np.linalg.eigh(info)
    if w.max() <= 0:
        raise FactError("an edge information matrix has no positive eigenvalue")
    return (V * np.maximum(w, 1e-9 * w.max())) @ V.T


def _pose3(T: np.ndarray):
    """gtsam Pose3 with the rotation projected onto SO(3) (poses read from text are slightly off)."""
    import gtsam

    return gtsam.Pose3(gtsam.Rot3.ClosestTo(T[:3, :3]), T[:3, 3])


def _common_scale(infos: Sequence[np.ndarray]) -> float:
    """The one factor that makes the median translation information 1/EDGE_SIGMA_M^2 per axis."""
    for block in (slice(3, 6), slice(0, 6)):  # translation block, or the whole trace if it has none
        traces = [np.trace(info[block, block]) / (block.stop - block.start) for info in infos]
        if traces and np.median(traces) > 0:
            return 1.0 / (EDGE_SIGMA_M**2 * float(np.median(traces)))
    return 1.0


def _kernel(robust: RobustKernel, scale: float):
    import gtsam

    if robust == "cauchy":
        return gtsam.noiseModel.mEstimator.Cauchy.Create(scale)
    if robust == "huber":
        return gtsam.noiseModel.mEstimator.Huber.Create(scale)
    if robust == "none":
        return None
    raise FactError(f"unknown robust kernel {robust!r}; choose 'cauchy', 'huber' or 'none'")


def optimise_pose_graph(
    poses: np.ndarray,
    edges: Sequence[Edge],
    fixed: Collection[int] = (0,),
    hard_edges: Collection[tuple[int, int]] = frozenset(),
    *,
    hard_scale: float = 1e6,
    edge_weights: Mapping[tuple[int, int], float] | None = None,
    max_iter: int = 100,
    robust: RobustKernel = "cauchy",
    kernel_scale: float = LOOP_KERNEL_SCALE,
) -> np.ndarray:
    """Levenberg-Marquardt over gtsam BetweenFactorPose3 edges; returns new poses T_world_sensor.

    Fixed poses (and the first pose of any component without one) are held by a strong prior at their
    current value. Informations are rescaled by one common factor (see EDGE_SIGMA_M); edges whose key
    (target, source) is in ``hard_edges`` get ``hard_scale`` more, and ``edge_weights`` multiplies chosen
    edges' informations (weight 0 leaves the edge out). Loop edges that are not hard go through the
    ``robust`` kernel of whitened scale ``kernel_scale``: 'cauchy' (from a Huber solution), 'huber', or
    'none' (Gaussian like the others).
    """
    import gtsam

    poses = np.asarray(poses, dtype=np.float64)
    n = len(poses)
    for k in fixed:
        if not 0 <= k < n:
            raise FactError(f"fixed pose {k} is not one of {n}")
    for e in edges:
        if not (0 <= e.target < n and 0 <= e.source < n):
            raise FactError(f"edge ({e.target}, {e.source}) does not join two of {n} poses")
    kernels = [_kernel(k, kernel_scale) for k in (["huber", "cauchy"] if robust == "cauchy" else [robust])]
    hard = set(hard_edges)
    weights = {e.key: (edge_weights or {}).get(e.key, 1.0) * (hard_scale if e.key in hard else 1.0) for e in edges}
    edges = [e for e in edges if weights[e.key] > 0]
    scale = _common_scale([e.information for e in edges])
    factors = [(e, _positive_definite(e.information * scale * weights[e.key])) for e in edges]
    values = gtsam.Values()
    for k in range(n):
        values.insert(k, _pose3(poses[k]))
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(max_iter)
    params.setRelativeErrorTol(1e-10)
    params.setAbsoluteErrorTol(1e-12)
    prior = gtsam.noiseModel.Gaussian.Information(np.eye(6) * 1e10)
    anchors = _anchors(n, edges, fixed)
    # Cauchy runs from Huber's solution: Huber is convex in the loops' errors, so correct loops close from a
    # drifted start (rechained odometry) and a wrong one pulls with a bounded force; Cauchy then lets that
    # pull fade. Cauchy alone from a start drifted by many kernel scales can keep correct loops open.
    for kernel in kernels:
        graph = gtsam.NonlinearFactorGraph()
        for e, info in factors:
            noise = gtsam.noiseModel.Gaussian.Information(info)
            if kernel is not None and e.kind == "loop" and e.key not in hard:
                noise = gtsam.noiseModel.Robust.Create(kernel, noise)
            graph.add(gtsam.BetweenFactorPose3(e.target, e.source, _pose3(e.T), noise))
        for k in anchors:
            graph.add(gtsam.PriorFactorPose3(k, _pose3(poses[k]), prior))
        values = gtsam.LevenbergMarquardtOptimizer(graph, values, params).optimize()
    return np.stack([values.atPose3(k).matrix() for k in range(n)])


def rechain(poses: np.ndarray, edges: Sequence[Edge], kinds: Collection[EdgeKind] = ("odometry",)) -> np.ndarray:
    """Poses re-composed along the edges (pose_j = pose_i T_i_j, breadth first), keeping poses[0].

    Only edges of the given kinds are followed; a part not linked to scan 0 keeps the pose of its
    lowest-index scan and is re-chained from there.
    """
    poses = np.asarray(poses, dtype=np.float64)
    links: dict[int, list[tuple[int, np.ndarray]]] = defaultdict(list)
    for e in edges:
        if e.kind in kinds:
            links[e.target].append((e.source, e.T))
            links[e.source].append((e.target, invert(e.T)))
    out = poses.copy()
    seen: set[int] = set()
    for root in range(len(poses)):
        if root in seen:
            continue
        seen.add(root)
        queue = deque([root])
        while queue:
            a = queue.popleft()
            for b, T_ab in links[a]:
                if b not in seen:
                    out[b] = out[a] @ T_ab
                    seen.add(b)
                    queue.append(b)
    return out
