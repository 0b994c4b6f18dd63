"""How well a scan's geometry pins down translation: the point-to-plane information of its planar patches.

A registration is degenerate along a direction when no surface faces it (Zhang, Kaess and Singh, ICRA
2016: a small eigenvalue of the cost's Hessian). For point-to-plane alignment the translation block of
that Hessian is the sum of n n^T over the planar points' normals n. Here it is averaged, so its
eigenvalues are shares in [0, 1] summing to 1: a simulated corridor or open highway gives 0.002-0.004
along the direction of travel (the normals' noise), a street with cross streets and poles 0.05 and up.

Along such a direction a wrong estimate leaves the clouds overlapping just as well, so the FACT features
cannot see it, and a registration that converged there does not undo it: a slide there needs another source
(a registration that had not converged and moves on, odometry, GNSS, a loop closure through a
better-constrained place: fact.mapping.evidence).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from fact.io.scene import Scene

WEAK_CONSTRAINT = 0.01  # smallest eigenvalue share below which a direction counts as unconstrained
MAX_RANGE_M = 40.0  # far points are sparse: their normals are noise
SAMPLE_POINTS = 4000
NEIGHBOURS = 12
MIN_PLANARITY = 0.3  # (l2 - l1) / l3 of the neighbourhood covariance's eigenvalues l1 <= l2 <= l3


@dataclass(frozen=True)
class Constraint:
    """The weakest translation direction of a scan (unit vector, scan frame) and its eigenvalue share."""

    share: float
    axis: tuple[float, float, float]

    @property
    def weak(self) -> bool:
        return self.share < WEAK_CONSTRAINT


def translation_constraint(points: np.ndarray, seed: int = 0) -> Constraint:
    """The weakest-constrained translation of point-to-plane alignment against ``points`` (N, 3), scan frame.

    Normals from the NEIGHBOURS nearest of up to SAMPLE_POINTS random points within MAX_RANGE_M; only
    planar neighbourhoods count. Fewer than NEIGHBOURS usable points: share 0 along x (nothing constrains).
    """
    p = np.asarray(points, np.float64)
    p = p[np.linalg.norm(p, axis=1) < MAX_RANGE_M]
    if len(p) > SAMPLE_POINTS:
        p = p[np.random.default_rng(seed).choice(len(p), SAMPLE_POINTS, replace=False)]
    if len(p) < NEIGHBOURS:
        return Constraint(0.0, (1.0, 0.0, 0.0))
    _, nn = cKDTree(p).query(p, NEIGHBOURS)
    q = p[nn] - p[nn].mean(1, keepdims=True)
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", q, q))
    planar = (w[:, 1] - w[:, 0]) > MIN_PLANARITY * np.maximum(w[:, 2], 1e-12)
    if not planar.any():
        return Constraint(0.0, (1.0, 0.0, 0.0))
    n = v[planar, :, 0]
    hw, hv = np.linalg.eigh(n.T @ n / len(n))
    axis = hv[:, 0] * (1.0 if hv[np.argmax(np.abs(hv[:, 0])), 0] >= 0 else -1.0)  # sign: largest entry positive
    return Constraint(float(max(hw[0], 0.0)), tuple(float(x) for x in axis))


def scan_constraint(scene: Scene, i: int) -> Constraint:
    """How well scan i of a scene pins down translation, computed once per scan (kept in scene.constraints)."""
    if i not in scene.constraints:
        scene.constraints[i] = translation_constraint(scene.scans[i].points)
    return scene.constraints[i]
