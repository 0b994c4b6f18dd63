"""Farthest point sampling (FPS) of a fixed number of points."""

from __future__ import annotations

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
    cols = [np.ascontiguousarray(points[:, i], dtype=np.float64) for i in range(3)]
    dist = np.full(n, np.inf)
    tmp, sq = np.empty(n), np.empty(n)
    idx = np.empty(m, np.int64)
    j = start
    for i in range(m):
        idx[i] = j
        np.subtract(cols[0], cols[0][j], out=tmp)
        np.multiply(tmp, tmp, out=tmp)
        for c in cols[1:]:
            np.subtract(c, c[j], out=sq)
            np.multiply(sq, sq, out=sq)
            tmp += sq
        np.minimum(dist, tmp, out=dist)
        j = int(dist.argmax())
    return idx if m == k else idx[np.arange(k) % m]
