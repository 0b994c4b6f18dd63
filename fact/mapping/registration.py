"""Pairwise scan registration: Open3D point-to-plane ICP (the paper's) and small_gicp GICP / VGICP.

Every method returns a ``RegResult`` whose ``T`` is ``T_target_source`` and whose ``information`` is a
6x6 matrix ROTATION-FIRST ``[rx ry rz tx ty tz]`` in the SOURCE frame, i.e. for the right perturbation
``T exp(xi)``. That is the tangent gtsam's ``BetweenFactorPose3`` uses for an edge ``T_i_j`` (and g2o's,
up to its translation-first order), so the matrix can go into the pose graph unchanged.

Verified orders (tests/test_registration.py):
- Open3D ``get_information_matrix_from_point_clouds`` is rotation-first but for the LEFT perturbation
  ``exp(xi) T`` about the target origin (it linearises at the target points); we convert it with the adjoint.
  It is point-to-point information: its translation block is (correspondences) x I, blind to degeneracy.
- small_gicp's ``RegistrationResult.H`` is rotation-first for the right perturbation (its ``se3_exp``
  takes ``[omega, v]`` and the update is ``T <- T exp(delta)``): used as it is.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np

from fact.errors import FactError
from fact.sensors import SensorModel

RegMethod = Literal["icp_p2l", "gicp", "vgicp"]
IcpInformation = Literal["open3d", "plane"]


@dataclass
class RegResult:
    """Outcome of one registration: T_target_source, quality numbers and the edge information."""

    T: np.ndarray  # 4x4 T_target_source
    fitness: float  # fraction of (registered) source points with a target neighbour within max_corr
    inlier_rmse: float  # RMSE of those neighbour distances, metres
    information: np.ndarray  # 6x6 rotation-first, source frame (right perturbation)
    method: str
    converged: bool | None = None
    iterations: int | None = None
    num_inliers: int | None = None


def _skew(v: np.ndarray) -> np.ndarray:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def adjoint(T: np.ndarray) -> np.ndarray:
    """6x6 rotation-first adjoint of T: ``exp(Ad_T xi) = T exp(xi) T^-1``."""
    R, t = T[:3, :3], T[:3, 3]
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, 3:] = R
    A[3:, :3] = _skew(t) @ R
    return A


def left_to_right_information(info_left: np.ndarray, T: np.ndarray) -> np.ndarray:
    """Information for the perturbation ``exp(xi) T`` re-expressed for ``T exp(xi)`` (both rotation-first)."""
    A = adjoint(T)
    out = A.T @ info_left @ A
    return 0.5 * (out + out.T)


def _checked(points: np.ndarray, what: str) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise FactError(f"{what} points must be (N,3), got {pts.shape}")
    if len(pts) < 10:
        raise FactError(f"{what} has {len(pts)} points, too few to register")
    return pts


def _init(init: np.ndarray | None) -> np.ndarray:
    return np.eye(4) if init is None else np.asarray(init, dtype=np.float64)


def _plane_information(src_aligned: np.ndarray, normals: np.ndarray, corr: np.ndarray) -> np.ndarray:
    """Point-to-plane Gauss-Newton information, rotation-first, left perturbation in the target frame."""
    p, n = src_aligned[corr[:, 0]], normals[corr[:, 1]]
    a = np.hstack([np.cross(p, n), n])  # d(n . exp(xi) p) / d xi
    return a.T @ a


def icp_point_to_plane(
    source_pts: np.ndarray,
    target_pts: np.ndarray,
    init: np.ndarray | None = None,
    *,
    max_corr: float = 0.1,
    normal_radius: float = 2.0,
    normal_max_nn: int = 175,
    max_iter: int = 30,
    voxel: float | None = None,
    information: IcpInformation = "open3d",
) -> RegResult:
    """Open3D point-to-plane ICP with the paper's settings (target normals r=2 m / 175 nn, 0.1 m correspondences).

    ``voxel`` downsamples both clouds first (None = paper behaviour). ``information='open3d'`` uses
    Open3D's point-to-point information matrix; ``'plane'`` the point-to-plane one, which shows degeneracy.
    """
    import open3d as o3d

    reg = o3d.pipelines.registration
    src, tgt = o3d.geometry.PointCloud(), o3d.geometry.PointCloud()
    src.points = o3d.utility.Vector3dVector(_checked(source_pts, "source"))
    tgt.points = o3d.utility.Vector3dVector(_checked(target_pts, "target"))
    if voxel:
        src, tgt = src.voxel_down_sample(voxel), tgt.voxel_down_sample(voxel)
    tgt.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=normal_radius, max_nn=normal_max_nn))
    res = reg.registration_icp(
        src,
        tgt,
        max_corr,
        _init(init),
        reg.TransformationEstimationPointToPlane(),
        reg.ICPConvergenceCriteria(max_iteration=max_iter),
    )
    T = np.array(res.transformation)
    if information == "open3d":
        info_left = np.array(reg.get_information_matrix_from_point_clouds(src, tgt, max_corr, T))
    elif information == "plane":
        corr = np.asarray(res.correspondence_set)
        src_aligned = np.asarray(src.points) @ T[:3, :3].T + T[:3, 3]
        info_left = _plane_information(src_aligned, np.asarray(tgt.normals), corr.reshape(-1, 2))
    else:
        raise FactError(f"unknown ICP information {information!r}; choose 'open3d' or 'plane'")
    return RegResult(
        T=T,
        fitness=float(res.fitness),
        inlier_rmse=float(res.inlier_rmse),
        information=left_to_right_information(info_left, T),
        method="icp_p2l",
        num_inliers=len(res.correspondence_set),
    )


def _gicp_cloud(points: np.ndarray, voxel: float | None, num_neighbors: int, num_threads: int):
    import small_gicp

    if voxel:
        return small_gicp.preprocess_points(points, voxel, num_neighbors=num_neighbors, num_threads=num_threads)
    cloud = small_gicp.PointCloud(points)
    tree = small_gicp.KdTree(cloud, num_threads=num_threads)
    small_gicp.estimate_covariances(cloud, tree, num_neighbors=num_neighbors, num_threads=num_threads)
    return cloud, tree


def gicp(
    source_pts: np.ndarray,
    target_pts: np.ndarray,
    init: np.ndarray | None = None,
    *,
    method: Literal["gicp", "vgicp"] = "gicp",
    voxel: float | None = 0.25,
    max_corr: float = 1.0,
    vgicp_resolution: float = 1.0,
    num_neighbors: int = 20,
    max_iter: int = 30,
    num_threads: int = 2,
) -> RegResult:
    """small_gicp GICP (k-d tree correspondences) or VGICP (Gaussian voxel map) after a ``voxel`` downsample.

    Fitness and inlier RMSE are measured like Open3D's: nearest target neighbour within ``max_corr``.
    """
    import small_gicp

    if method not in ("gicp", "vgicp"):
        raise FactError(f"unknown GICP method {method!r}; choose 'gicp' or 'vgicp'")
    source, _ = _gicp_cloud(_checked(source_pts, "source"), voxel, num_neighbors, num_threads)
    target, target_tree = _gicp_cloud(_checked(target_pts, "target"), voxel, num_neighbors, num_threads)
    common = dict(max_correspondence_distance=max_corr, num_threads=num_threads, max_iterations=max_iter)
    if method == "gicp":
        res = small_gicp.align(target, source, target_tree, _init(init), registration_type="GICP", **common)
    else:
        voxelmap = small_gicp.GaussianVoxelMap(vgicp_resolution)
        voxelmap.insert(target)
        res = small_gicp.align(voxelmap, source, _init(init), **common)
    T = np.array(res.T_target_source)
    src = source.points()[:, :3]
    _, sq = target_tree.batch_nearest_neighbor_search(src @ T[:3, :3].T + T[:3, 3], num_threads=num_threads)
    sq = np.asarray(sq, dtype=np.float64)
    inl = sq[sq <= max_corr**2]
    H = np.array(res.H)
    return RegResult(
        T=T,
        fitness=float(len(inl) / len(src)),
        inlier_rmse=float(np.sqrt(inl.mean())) if len(inl) else float("inf"),
        information=0.5 * (H + H.T),
        method=method,
        converged=bool(res.converged),
        iterations=int(res.iterations),
        num_inliers=int(res.num_inliers),
    )


def register(
    source_pts: np.ndarray, target_pts: np.ndarray, init: np.ndarray | None = None, method: RegMethod = "gicp", **kw
) -> RegResult:
    """Register source into target with the named method ('icp_p2l', 'gicp' or 'vgicp')."""
    if method == "icp_p2l":
        return icp_point_to_plane(source_pts, target_pts, init, **kw)
    if method in ("gicp", "vgicp"):
        return gicp(source_pts, target_pts, init, method=method, **kw)
    raise FactError(f"unknown registration method {method!r}; choose 'icp_p2l', 'gicp' or 'vgicp'")


def crop_range(points: np.ndarray, sensor: SensorModel | None) -> np.ndarray:
    """Points within the sensor's [min_range, max_range] (all points when no sensor is given)."""
    if sensor is None:
        return points
    r = np.linalg.norm(points, axis=1)
    return points[(r >= sensor.min_range_m) & (r <= sensor.max_range_m)]


# Coarse stage before the chosen method: GICP on 1 m voxels with wide correspondences, so that scans a few
# metres apart converge from the constant-velocity guess (wider still for the first pair, which has none).
COARSE = {"voxel": 1.0, "max_corr": 2.5}
COARSE_FIRST_MAX_CORR = 6.0
# Last stage of a re-registration (a fix, not odometry): from the 0.25 m voxel result, which sat 2-5 cm off in
# a car park and in a real HDL-32E pair, 0.1 m voxels reach ~1 cm (~0.03-0.15 s more per pair).
FINE = {"voxel": 0.1, "max_corr": 0.3}


def reregister(source: np.ndarray, target: np.ndarray, init: np.ndarray, *, coarse: bool = False) -> RegResult:
    """GICP as a fix: an optional coarse stage, the odometry stage, then the fine one (its fitness is reported)."""
    guess = register(source, target, init, "gicp", **COARSE).T if coarse else init
    guess = register(source, target, guess, "gicp").T
    return register(source, target, guess, "gicp", **FINE)
