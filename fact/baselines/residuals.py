"""Registration residuals at the estimated transform, what a registration reports of itself: fitness (the share
of source points with a target neighbour within max_corr, as Open3D measures it) and the inlier RMSE of three
residuals: point to point, point to plane (the target's local normal) and GICP's (the Mahalanobis distance under
both points' covariances, as GICP minimises it). Nothing is re-registered: the clouds are judged where T puts
them."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fact.errors import FactError
from fact.geometry import transform_points
from fact.mapping.registration import prepared_cloud


@dataclass
class Residuals:
    fitness: float
    point_rmse: float
    plane_rmse: float
    gicp_rmse: float
    n_inliers: int


def residuals(
    target_pts: np.ndarray,
    source_pts: np.ndarray,
    T_target_source: np.ndarray,
    *,
    voxel: float = 0.25,
    max_corr: float = 1.0,
    num_neighbors: int = 20,
) -> Residuals:
    """The residuals of the source mapped by T against the target, both downsampled to ``voxel`` (0: not)."""
    T = np.asarray(T_target_source, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise FactError(f"T_target_source must be a finite 4x4 transform, got shape {T.shape}")
    target, tree = prepared_cloud(target_pts, "target", voxel or None, num_neighbors, 1)
    source, _ = prepared_cloud(source_pts, "source", voxel or None, num_neighbors, 1)
    src = transform_points(T, source.points()[:, :3])
    idx, sq = tree.batch_nearest_neighbor_search(src, num_threads=1)
    idx, sq = np.asarray(idx, np.int64), np.asarray(sq, np.float64)
    inl = np.flatnonzero(sq <= max_corr**2)
    if not len(inl):
        return Residuals(0.0, float("inf"), float("inf"), float("inf"), 0)
    tgt_pts, tgt_cov = target.points()[:, :3], np.asarray(target.covs())[:, :3, :3]
    d = src[inl] - tgt_pts[idx[inl]]
    C_t = tgt_cov[idx[inl]]
    normals = np.linalg.eigh(C_t)[1][:, :, 0]  # the target's local normal: its covariance's least axis
    R = T[:3, :3]
    C = C_t + R @ np.asarray(source.covs())[inl, :3, :3] @ R.T
    maha = np.einsum("ni,ni->n", d, np.linalg.solve(C + 1e-9 * np.eye(3), d[..., None])[..., 0])
    return Residuals(
        fitness=float(len(inl) / len(src)),
        point_rmse=float(np.sqrt(np.mean(sq[inl]))),
        plane_rmse=float(np.sqrt(np.mean(np.einsum("ni,ni->n", d, normals) ** 2))),
        gicp_rmse=float(np.sqrt(np.mean(maha))),
        n_inliers=int(len(inl)),
    )
