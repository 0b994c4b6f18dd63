"""Trajectory error metrics: absolute trajectory error (ATE) and relative pose error (RPE).

Both compare an estimated trajectory with ground truth, pose k with pose k (poses ``T_world_sensor``,
(N,4,4)); the two worlds may differ by a rigid transform, which ATE removes by a least-squares
alignment (Umeyama / Horn, no scale) and RPE does not see. Metres and degrees.
"""

from __future__ import annotations

from typing import Literal

import numpy as np

from fact.errors import FactError
from fact.geometry import invert, make_T, rotation_angle

Align = Literal["se3", "none"]


def _check(est: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    est, gt = np.asarray(est, dtype=np.float64), np.asarray(gt, dtype=np.float64)
    for name, p in (("estimated", est), ("ground-truth", gt)):
        if p.ndim != 3 or p.shape[1:] != (4, 4):
            raise FactError(f"{name} trajectory must be (N,4,4) poses, got shape {p.shape}")
    if len(est) != len(gt):
        raise FactError(f"{len(est)} estimated poses for {len(gt)} ground-truth poses")
    if len(est) < 2:
        raise FactError(f"a trajectory error needs at least 2 poses, got {len(est)}")
    return est, gt


def _stats(err: np.ndarray) -> dict[str, float]:
    return {
        "rmse": float(np.sqrt(np.mean(err**2))),
        "mean": float(np.mean(err)),
        "median": float(np.median(err)),
        "max": float(np.max(err)),
    }


def rigid_alignment(source: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The rigid T (4x4, no scale) minimising sum |T source_k - target_k|^2 over (N,3) point pairs."""
    source, target = np.asarray(source, dtype=np.float64), np.asarray(target, dtype=np.float64)
    if source.shape != target.shape or source.ndim != 2 or source.shape[1] != 3:
        raise FactError(f"alignment needs two (N,3) point sets of one shape, got {source.shape} and {target.shape}")
    mu_s, mu_t = source.mean(axis=0), target.mean(axis=0)
    U, _, Vt = np.linalg.svd((target - mu_t).T @ (source - mu_s))
    S = np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt)) or 1.0])  # a rotation, never a reflection
    R = U @ S @ Vt
    return make_T(R, mu_t - R @ mu_s)


def ate(est: np.ndarray, gt: np.ndarray, align: Align = "se3") -> dict[str, float]:
    """Position error of the estimate against ground truth, after aligning it onto gt ('se3') or as is ('none')."""
    est, gt = _check(est, gt)
    if align not in ("se3", "none"):
        raise FactError(f"unknown alignment {align!r} (choose se3 or none)")
    p, q = est[:, :3, 3], gt[:, :3, 3]
    if align == "se3":
        T = rigid_alignment(p, q)
        p = p @ T[:3, :3].T + T[:3, 3]
    return _stats(np.linalg.norm(p - q, axis=1))


def rpe(est: np.ndarray, gt: np.ndarray, delta: int = 1) -> dict[str, float]:
    """Error of the relative motions over index pairs (k, k+delta): translation in metres, rotation in degrees."""
    est, gt = _check(est, gt)
    if not 1 <= delta < len(est):
        raise FactError(f"delta must lie in 1..{len(est) - 1}, got {delta}")
    rel_est = np.stack([invert(a) @ b for a, b in zip(est[:-delta], est[delta:])])
    rel_gt = np.stack([invert(a) @ b for a, b in zip(gt[:-delta], gt[delta:])])
    E = np.stack([invert(g) @ e for g, e in zip(rel_gt, rel_est)])
    trans = np.linalg.norm(E[:, :3, 3], axis=1)
    rot = np.degrees([rotation_angle(T) for T in E])
    return {
        "trans_rmse_m": float(np.sqrt(np.mean(trans**2))),
        "trans_mean_m": float(np.mean(trans)),
        "rot_rmse_deg": float(np.sqrt(np.mean(rot**2))),
        "rot_mean_deg": float(np.mean(rot)),
        "pairs": len(E),
    }
