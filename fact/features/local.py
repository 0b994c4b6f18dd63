"""The per-point feature definitions: their order, the neighbourhood radius and differential entropy.

Every module that builds or reads the (N, 8) feature matrix uses FEATURE_NAMES for the column order.
"""

from __future__ import annotations

import numpy as np

FEATURE_NAMES: tuple[str, ...] = (
    "origin",  # 0 for a point of P0 (target), 1 for P1 (source)
    "entropy_joint",  # h(Omega_joint), neighbourhood in P0 u P1
    "entropy_own",  # h(Omega_own), neighbourhood in the point's own cloud
    "sinkhorn",  # debiased Sinkhorn divergence between the P0 and P1 points of Omega_joint
    "covisibility_score",  # the point's score seen from the other sensor
    "count_ratio_joint",  # |Omega_joint| / |P0 u P1|
    "count_ratio_own",  # |Omega_own| / |P_own|
    "range",  # ||p|| in the aligned (target) frame
)
N_FEATURES = len(FEATURE_NAMES)
FEATURE_INDEX: dict[str, int] = {name: i for i, name in enumerate(FEATURE_NAMES)}

RADIUS_K = 5
RADIUS_MIN_M = 0.5
RADIUS_MAX_M = 7.5

# Covariance eigenvalues are floored at (1 mm)^2, so flat, one-point, two- and three-point
# neighbourhoods (singular covariance) get a finite entropy; ENTROPY_FLOOR is that of a single point.
COV_EIG_FLOOR = 1e-6
# Sinkhorn feature when the neighbourhood holds no point of the other cloud (divergences are >= 0).
SINKHORN_EMPTY = -1.0


def neighbourhood_radius(
    d: np.ndarray,
    d_other: np.ndarray,
    alpha: float,
    *,
    k: int = RADIUS_K,
    r_min: float = RADIUS_MIN_M,
    r_max: float = RADIUS_MAX_M,
) -> np.ndarray:
    """sqrt(2) sin(k alpha) d d~ / sqrt(d^2 + d~^2), clipped to [r_min, r_max] (paper Sec. 4.1)."""
    d, d_other = np.asarray(d, np.float64), np.asarray(d_other, np.float64)
    denom = np.sqrt(d**2 + d_other**2)
    r = np.sqrt(2.0) * np.sin(k * alpha) * d * d_other / np.where(denom > 0, denom, 1.0)
    return np.clip(r, r_min, r_max)


def gaussian_entropy(cov: np.ndarray, floor: float = COV_EIG_FLOOR) -> np.ndarray:
    """0.5 ln((2 pi e)^3 det Sigma) of (..., 3, 3) covariances, eigenvalues floored at ``floor``."""
    lam = np.maximum(np.linalg.eigvalsh(np.asarray(cov, np.float64)), floor)
    return 0.5 * (3.0 * np.log(2.0 * np.pi * np.e) + np.log(lam).sum(-1))


ENTROPY_FLOOR = float(gaussian_entropy(np.zeros((3, 3))))


def segment_covariances(v: np.ndarray, starts: np.ndarray, weights: np.ndarray | None = None):
    """Counts and sample covariances (ddof=1) of the weighted rows of each segment of v.

    v: (E,3) rows (best centred per segment), segments start at ``starts`` (non-empty, in order),
    weights: (E,) 0/1 membership. Segments with fewer than two members get a zero covariance.
    """
    v = np.asarray(v, np.float64)
    w = np.ones(len(v)) if weights is None else np.asarray(weights, np.float64)
    vw = v * w[:, None]
    n = np.add.reduceat(w, starts)
    s1 = np.add.reduceat(vw, starts)
    s2 = np.add.reduceat(vw[:, :, None] * v[:, None, :], starts)
    safe = np.maximum(n, 1.0)[:, None, None]
    scatter = s2 - s1[:, :, None] * s1[:, None, :] / safe
    cov = np.where((n >= 2)[:, None, None], scatter / np.maximum(n - 1.0, 1.0)[:, None, None], 0.0)
    return n.astype(np.int64), cov
