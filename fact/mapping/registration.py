"""Pairwise scan registration: Open3D point-to-plane ICP (the paper's) and small_gicp GICP / VGICP.

Every method returns a ``RegResult`` whose ``T`` is ``T_target_source`` and whose ``information`` is a
6x6 matrix ROTATION-FIRST ``[rx ry rz tx ty tz]`` in the SOURCE frame, i.e. for the right perturbation
``T exp(xi)``. That is the tangent gtsam's ``BetweenFactorPose3`` uses for an edge ``T_i_j`` (and g2o's,
up to its translation-first order), so the matrix can go into the pose graph unchanged.

By default that information is the ONE model of ``pair_information``, computed from the pair's clouds at
the final T whatever the method (kiss-icp odometry calls it too), so that edges of every method weigh
alike in the pose graph. The methods' own matrices stay available (``information=`` 'open3d' / 'plane' /
'small_gicp'): on one test pair Open3D's and small_gicp's differ by 60-1150x per diagonal entry.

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
from scipy.spatial import cKDTree

from fact.content_cache import ContentCache, content_key
from fact.errors import FactError
from fact.mapping.degeneracy import MIN_PLANARITY
from fact.sensors import SensorModel

RegMethod = Literal["icp_p2l", "gicp", "vgicp"]
IcpInformation = Literal["model", "open3d", "plane"]
GicpInformation = Literal["model", "small_gicp"]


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


# The information model shared by every registration method (``pair_information``). Why point-to-plane:
# the residual that lidar noise perturbs on the surfaces that make up a street is the distance along the
# surface normal, and the Gauss-Newton Hessian of that residual is what shows degeneracy (no normal along a
# corridor: no information along it). Point-to-point information (Open3D's) is count x I, blind to it;
# small_gicp's Hessian is a GICP one whose scale follows its covariance regularisation (normal eigenvalue
# 1e-3 of the in-plane ones) and the method's voxel size, not a unit, so methods and settings disagreed.
# Here both clouds are first reduced to INFO_VOXEL centroids: where a cloud holds more than one point per
# voxel the count follows the overlapping surface area, not the sensor's density, and never the method's
# own downsampling or correspondence distance. Correspondences are the nearest target centroids within
# INFO_MAX_CORR of the aligned source centroids whose target neighbourhood is planar, and the Hessian is
# divided by INFO_SIGMA_M^2, a nominal point-to-plane residual standard deviation per correspondence.
# Units: 1/m^2 (translation), 1/rad^2 (rotation), 1/(m rad) between. Correspondences count as independent,
# so the absolute value is over-confident (a 15k-point scan pair says 1-2 mm); ratios between edges are
# what it is for (the pose graph sets the common scale: EDGE_SIGMA_M in posegraph.py).
INFO_VOXEL = 0.25  # m, the centroid grid of both clouds
INFO_MAX_CORR = 0.5  # m, centroid to centroid: two centroids of one surface lie up to ~a voxel apart
INFO_NEIGHBOURS = 12  # target centroids per normal (~0.5 m neighbourhoods at INFO_VOXEL)
INFO_SIGMA_M = 0.05  # m, nominal point-to-plane residual of one centroid correspondence


def _voxel_centroids(points: np.ndarray, voxel: float) -> np.ndarray:
    keys = np.floor(points / voxel).astype(np.int64)
    keys -= keys.min(0)
    dims = keys.max(0) + 1
    _, inv, counts = np.unique((keys[:, 0] * dims[1] + keys[:, 1]) * dims[2] + keys[:, 2],
                               return_inverse=True, return_counts=True)  # fmt: skip
    sums = np.stack([np.bincount(inv.ravel(), weights=points[:, d], minlength=len(counts)) for d in range(3)], 1)
    return sums / counts[:, None]


def _planar_normals(points: np.ndarray) -> tuple[cKDTree, np.ndarray, np.ndarray]:
    """k-d tree, unit normals and a planar mask of points (neighbourhood covariance, degeneracy.py's test)."""
    tree = cKDTree(points)
    k = min(INFO_NEIGHBOURS, len(points))
    if k < 3:
        return tree, np.zeros((len(points), 3)), np.zeros(len(points), bool)
    _, nn = tree.query(points, k)
    q = points[nn] - points[nn].mean(1, keepdims=True)
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))
    planar = (w[:, 1] - w[:, 0]) > MIN_PLANARITY * np.maximum(w[:, 2], 1e-12)
    return tree, v[:, :, 0], planar


def plane_jacobian(source: np.ndarray, normals: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Rows d(n . (T exp(xi) s - q)) / d xi, rotation-first: ``[s x R^T n, R^T n]`` per source point s."""
    m = normals @ R  # R^T n, the target normal in the source frame
    return np.hstack([np.cross(source, m), m])


def pair_information(
    source_pts: np.ndarray,
    target_pts: np.ndarray,
    T: np.ndarray,
    *,
    voxel: float = INFO_VOXEL,
    max_corr: float = INFO_MAX_CORR,
    sigma: float = INFO_SIGMA_M,
) -> np.ndarray:
    """The edge information of the pair at T = T_target_source: 6x6, rotation-first, right perturbation.

    The point-to-plane Gauss-Newton Hessian over centroid correspondences divided by sigma^2 (see
    INFO_SIGMA_M); symmetric positive semi-definite, zero when nothing planar overlaps.
    """
    T = np.asarray(T, dtype=np.float64)
    src = _voxel_centroids(_checked(source_pts, "source"), voxel)
    tgt = _voxel_centroids(_checked(target_pts, "target"), voxel)
    tree, normals, planar = _planar_normals(tgt)
    d, idx = tree.query(src @ T[:3, :3].T + T[:3, 3], distance_upper_bound=max_corr)
    hit = np.isfinite(d)
    hit[hit] = planar[idx[hit]]
    a = plane_jacobian(src[hit], normals[idx[hit]], T[:3, :3])
    info = a.T @ a / sigma**2
    return 0.5 * (info + info.T)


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
    information: IcpInformation = "model",
) -> RegResult:
    """Open3D point-to-plane ICP with the paper's settings (target normals r=2 m / 175 nn, 0.1 m correspondences).

    ``voxel`` downsamples both clouds first (None = paper behaviour). ``information='model'`` is the
    shared model (``pair_information``); ``'open3d'`` Open3D's point-to-point information matrix;
    ``'plane'`` the point-to-plane one over ICP's own correspondences (Open3D normals, not comparable
    between methods).
    """
    import open3d as o3d

    if information not in ("model", "open3d", "plane"):
        raise FactError(f"unknown ICP information {information!r}; choose 'model', 'open3d' or 'plane'")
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
    if information == "model":
        info = pair_information(source_pts, target_pts, T)
    elif information == "open3d":
        info_left = np.array(reg.get_information_matrix_from_point_clouds(src, tgt, max_corr, T))
        info = left_to_right_information(info_left, T)
    else:
        corr = np.asarray(res.correspondence_set).reshape(-1, 2)
        src_aligned = np.asarray(src.points) @ T[:3, :3].T + T[:3, 3]
        info = left_to_right_information(_plane_information(src_aligned, np.asarray(tgt.normals), corr), T)
    return RegResult(
        T=T,
        fitness=float(res.fitness),
        inlier_rmse=float(res.inlier_rmse),
        information=info,
        method="icp_p2l",
        num_inliers=len(res.correspondence_set),
    )


# Registration-ready clouds kept (fact.content_cache): a pair's two clouds at each stage's voxel size, and the
# scans that the next edges share.
PREPARED_CLOUDS = 16
_prepared: ContentCache = ContentCache(PREPARED_CLOUDS)


def prepared_cloud(points: np.ndarray, what: str, voxel: float | None, num_neighbors: int, num_threads: int):
    """small_gicp's downsampled cloud with covariances and its k-d tree, cached by content: a cloud registered
    again from other starts, or a scan that the next edge shares, is prepared once."""
    pts = _checked(points, what)
    key = content_key(pts, voxel, num_neighbors, num_threads)
    return _prepared.get(key, lambda: _prepare(pts, voxel, num_neighbors, num_threads))


def _prepare(points: np.ndarray, voxel: float | None, num_neighbors: int, num_threads: int):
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
    information: GicpInformation = "model",
) -> RegResult:
    """small_gicp GICP (k-d tree correspondences) or VGICP (Gaussian voxel map) after a ``voxel`` downsample.

    Fitness and inlier RMSE are measured like Open3D's: nearest target neighbour within ``max_corr``.
    ``information='model'`` is the shared model (``pair_information``); ``'small_gicp'`` the method's
    own Hessian (free: for stages whose information nobody reads). Prepared clouds are cached (prepared_cloud).
    """
    import small_gicp

    if method not in ("gicp", "vgicp"):
        raise FactError(f"unknown GICP method {method!r}; choose 'gicp' or 'vgicp'")
    if information not in ("model", "small_gicp"):
        raise FactError(f"unknown GICP information {information!r}; choose 'model' or 'small_gicp'")
    source, _ = prepared_cloud(source_pts, "source", voxel, num_neighbors, num_threads)
    target, target_tree = prepared_cloud(target_pts, "target", voxel, num_neighbors, num_threads)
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
        information=pair_information(source_pts, target_pts, T) if information == "model" else 0.5 * (H + H.T),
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


def reregister(
    source: np.ndarray,
    target: np.ndarray,
    init: np.ndarray,
    *,
    coarse: bool = False,
    information: GicpInformation = "model",
    num_threads: int = 2,
) -> RegResult:
    """GICP as a fix: an optional coarse stage, the odometry stage, then the fine one (its fitness is reported;
    its ``information`` as gicp's: "small_gicp" where only T is read). In a forked worker take ``num_threads=1``
    (OpenMP's thread pool does not survive a fork)."""
    quick = {"information": "small_gicp", "num_threads": num_threads}  # only their T is used
    guess = register(source, target, init, "gicp", **COARSE, **quick).T if coarse else init
    guess = register(source, target, guess, "gicp", **quick).T
    return register(source, target, guess, "gicp", **FINE, information=information, num_threads=num_threads)
