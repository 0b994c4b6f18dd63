"""Whole-cloud distances between the two clouds of a pair where the estimate puts them (the paper's Fig. 5):
Chamfer (the mean of each point's distance to the other cloud, both ways, averaged), Hausdorff (the largest of
those distances) and the debiased Sinkhorn divergence of random subsets (fact.features.sinkhorn; cost
|x - y|^2 / 2, so a cloud and its translate by t are |t|^2 / 2 apart)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fact.errors import FactError
from fact.features.sinkhorn import sinkhorn_divergences
from fact.geometry import transform_points

SINKHORN_POINTS = 2000  # per cloud: the divergence's cost grows with the square of it


@dataclass
class CloudDistances:
    chamfer_m: float
    hausdorff_m: float
    sinkhorn: float  # m^2


def cloud_distances(
    target_pts: np.ndarray,
    source_pts: np.ndarray,
    T_target_source: np.ndarray,
    *,
    sinkhorn_points: int = SINKHORN_POINTS,
    blur: float = 0.05,
    seed: int = 0,
) -> CloudDistances:
    """The three distances between the target and the source mapped by T (clouds in their sensor frames)."""
    a = np.asarray(target_pts, np.float64)[:, :3]
    b = transform_points(np.asarray(T_target_source, np.float64), np.asarray(source_pts, np.float64)[:, :3])
    if not len(a) or not len(b) or not (np.isfinite(a).all() and np.isfinite(b).all()):
        raise FactError("cloud distances need two non-empty clouds of finite points")
    d_ab, _ = cKDTree(b).query(a)
    d_ba, _ = cKDTree(a).query(b)
    rng = np.random.default_rng(seed)
    sa = a[rng.choice(len(a), min(len(a), sinkhorn_points), replace=False)]
    sb = b[rng.choice(len(b), min(len(b), sinkhorn_points), replace=False)]
    centre = np.vstack([sa, sb]).mean(0)  # small coordinates (the divergence is translation invariant)
    sk = sinkhorn_divergences(sa - centre, [len(sa)], sb - centre, [len(sb)], blur=blur, dtype=np.float64)[0]
    return CloudDistances(
        chamfer_m=float(0.5 * (d_ab.mean() + d_ba.mean())),
        hausdorff_m=float(max(d_ab.max(), d_ba.max())),
        sinkhorn=float(sk),
    )
