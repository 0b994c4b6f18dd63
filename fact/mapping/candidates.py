"""Repair candidates of one edge: starting hypotheses refined by GICP coarse to fine, and a global registration
that needs no initial guess (Open3D FPFH features matched by RANSAC).

The candidates are only proposals: fact.repair scores each with FACT and keeps the best by its verdict.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from fact.geometry import pose_distance, se3_exp
from fact.mapping.registration import _planar_normals, _voxel_centroids, reregister

GLOBAL_VOXEL_M = 1.0  # FPFH on 1 m voxels: ~0.2 s for an HDL-32E pair, and the result refines to ~1 cm
GLOBAL_FEATURE_RADIUS_M = 5.0
SAME_POSE_M = 0.05  # refined results closer than this (translation + 10 m x rotation angle) are one candidate
# Point-to-plane stages of the refinement with one translation held: (voxel, max correspondence) in metres
HELD_STAGES = ((0.5, 1.0), (0.2, 0.3), (0.1, 0.2))
HELD_ITERATIONS = 15


@dataclass
class Candidate:
    """One refined hypothesis: where it started, where GICP took it, and how well the clouds then overlap."""

    source: str  # "current", "motion", "map", "global" (or a caller's name)
    T_init: np.ndarray
    T: np.ndarray  # T_target_source after refinement
    fitness: float
    inlier_rmse: float
    seconds: float
    also_from: list[str] = field(default_factory=list)  # other hypotheses that refined to the same pose


def global_registration(
    source: np.ndarray, target: np.ndarray, *, voxel: float = GLOBAL_VOXEL_M, seed: int = 0
) -> np.ndarray | None:
    """T_target_source from FPFH features matched by RANSAC (no initial guess); None when too few points."""
    import open3d as o3d

    reg = o3d.pipelines.registration
    o3d.utility.random.seed(seed)

    def prepared(points: np.ndarray):
        cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
        cloud = cloud.voxel_down_sample(voxel)
        cloud.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=2 * voxel, max_nn=30))
        fpfh = reg.compute_fpfh_feature(
            cloud, o3d.geometry.KDTreeSearchParamHybrid(radius=GLOBAL_FEATURE_RADIUS_M, max_nn=100)
        )
        return cloud, fpfh

    (src, f_src), (tgt, f_tgt) = prepared(source), prepared(target)
    if min(len(src.points), len(tgt.points)) < 10:
        return None
    dist = 1.5 * voxel
    checkers = [reg.CorrespondenceCheckerBasedOnEdgeLength(0.9), reg.CorrespondenceCheckerBasedOnDistance(dist)]
    res = reg.registration_ransac_based_on_feature_matching(
        src, tgt, f_src, f_tgt, True, dist, reg.TransformationEstimationPointToPoint(False), 3, checkers,
        reg.RANSACConvergenceCriteria(100_000, 0.999),
    )  # fmt: skip
    return np.array(res.transformation) if len(res.correspondence_set) >= 3 else None


def refine_hypotheses(
    source: np.ndarray, target: np.ndarray, inits: dict[str, np.ndarray], *, global_search: bool = True
) -> list[Candidate]:
    """Each starting T_target_source (and the global registration's) refined coarse to fine by GICP; starts, or
    results, on the same pose (SAME_POSE_M) are merged into the first, naming the others in also_from."""
    starts, t_global = dict(inits), 0.0
    if global_search:
        t = time.perf_counter()
        T_global = global_registration(source, target)
        if T_global is not None:
            starts["global"] = T_global
        t_global = time.perf_counter() - t
    out: list[Candidate] = []
    for name, T0 in starts.items():
        twin = next((c for c in out if pose_distance(c.T_init, T0) < SAME_POSE_M), None)
        if twin is not None:  # the same start refines to the same pose: no second registration
            twin.also_from.append(name)
            continue
        t = time.perf_counter()
        res = reregister(source, target, np.asarray(T0, np.float64), coarse=True)  # clouds prepared once (cached)
        seconds = time.perf_counter() - t + (t_global if name == "global" else 0.0)
        same = next((c for c in out if pose_distance(c.T, res.T) < SAME_POSE_M), None)
        if same is not None:
            same.also_from.append(name)
            continue
        out.append(Candidate(name, np.asarray(T0, np.float64), res.T, res.fitness, res.inlier_rmse, seconds))
    return out


def keep_along_axis(T: np.ndarray, T_reference: np.ndarray, axis: np.ndarray) -> np.ndarray:
    """T with its translation along ``axis`` (unit, target frame) replaced by T_reference's: a registration
    cannot see a slide along a direction the target scan does not constrain, the reference (motion model) can."""
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    out = np.array(T, np.float64)
    out[:3, 3] += a * float(a @ (T_reference[:3, 3] - T[:3, 3]))
    return out


def refine_holding_axis(
    source: np.ndarray, target: np.ndarray, T0: np.ndarray, axis: np.ndarray, *, iterations: int = HELD_ITERATIONS
) -> tuple[np.ndarray, float]:
    """T_target_source refined by point-to-plane Gauss-Newton in five degrees of freedom, its translation along
    ``axis`` (unit, target frame) held at T0's: where the target scan does not constrain that direction (a
    corridor), a registration slides along it; the rotation and the other two translations it does constrain.
    Returns T and its fitness (the share of source centroids within the last stage's correspondence distance of
    a planar target centroid)."""
    a = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    B = np.linalg.svd(np.eye(3) - np.outer(a, a))[0][:, :2]  # the two translations across the axis
    T, fitness = np.array(T0, np.float64), 0.0
    for voxel, max_corr in HELD_STAGES:
        src = _voxel_centroids(np.asarray(source, np.float64), voxel)
        tgt = _voxel_centroids(np.asarray(target, np.float64), voxel)
        tree, normals, planar = _planar_normals(tgt)
        for _ in range(iterations):
            p = src @ T[:3, :3].T + T[:3, 3]
            d, idx = tree.query(p, distance_upper_bound=max_corr)
            hit = np.isfinite(d)
            hit[hit] = planar[idx[hit]]
            fitness = float(hit.mean()) if len(hit) else 0.0
            if hit.sum() < 6:
                break
            n, q = normals[idx[hit]], tgt[idx[hit]]
            r = np.einsum("ij,ij->i", n, p[hit] - q)
            J = np.hstack([np.cross(p[hit], n), n @ B])  # d r / d (rotation, across-axis translation), left
            H = J.T @ J
            step = np.linalg.solve(H + 1e-6 * np.trace(H) * np.eye(5), -J.T @ r)
            T = se3_exp(np.concatenate([step[:3], B @ step[3:]])) @ T
            T = keep_along_axis(T, T0, a)  # the rotation moved it along the axis: back
            if np.linalg.norm(step) < 1e-5:
                break
    return T, fitness


def information_without_axis(information: np.ndarray, T: np.ndarray, axis: np.ndarray, keep: float = 0.0) -> np.ndarray:
    """A 6x6 information (rotation-first, right perturbation in the source frame) with only ``keep`` of its
    information on the translation along ``axis`` (unit, target frame), so that the pose graph decides that
    component (a small ``keep`` keeps the graph well posed where nothing else constrains it)."""
    b = T[:3, :3].T @ (np.asarray(axis, np.float64) / np.linalg.norm(axis))  # the axis in the source frame
    P = np.eye(6)
    P[3:, 3:] -= (1.0 - np.sqrt(keep)) * np.outer(b, b)
    return P.T @ np.asarray(information, np.float64) @ P
