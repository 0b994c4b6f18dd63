"""Farthest point sampling (FPS) of a fixed number of points."""

from __future__ import annotations

import numba
import numpy as np

from fact.errors import FactError


def farthest_point_sampling(points: np.ndarray, k: int, start: int = 0) -> np.ndarray:
    """Indices of k points chosen greedily, each the farthest from those already chosen.

    Starts at index ``start``; ties go to the lowest index. With fewer than k points every point is
    taken once in FPS order and the order is repeated cyclically to reach k (so the first n indices
    are a permutation of all points and index i equals index i mod n).
    """
    n = len(points)
    if n == 0:
        raise FactError("farthest point sampling of an empty point set")
    if not 0 <= start < n:
        raise ValueError(f"start index {start} outside 0..{n - 1}")
    m = min(k, n)
    idx = _fps(np.ascontiguousarray(points[:, :3], dtype=np.float64), m, start)
    return idx if m == k else idx[np.arange(k) % m]


@numba.njit(cache=True, nogil=True, fastmath={"nnan", "ninf", "nsz"})
def _fps(p, m, start):
    """FPS loop: squared distances in float64, (dx^2 + dy^2) + dz^2 (never contracted, so the samples are
    those of the plain numpy loop), the first of equal maxima: the maximum is found in the update's pass, its index
    after it."""
    n = p.shape[0]
    x, y, z = p[:, 0].copy(), p[:, 1].copy(), p[:, 2].copy()
    dist = np.full(n, np.inf)
    idx = np.empty(m, np.int64)
    j = start
    for i in range(m):
        idx[i] = j
        xj, yj, zj = x[j], y[j], z[j]
        best = -1.0
        for q in range(n):
            dx, dy, dz = x[q] - xj, y[q] - yj, z[q] - zj
            d = (dx * dx + dy * dy) + dz * dz
            d = d if d < dist[q] else dist[q]
            dist[q] = d
            best = d if d > best else best
        j = 0
        while dist[j] != best:
            j += 1
    return idx
