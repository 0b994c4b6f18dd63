"""Co-visibility of a registered pair: Katz hidden point removal (HPR) and the co-visibility score.

HPR (Katz et al. 2007) flips every point about a sphere of radius R centred on the viewpoint,
p' = p + 2 (R - |p|) p / |p| (viewpoint at the origin), and calls the points whose flips are
vertices of the convex hull of the flips plus the viewpoint visible. R = 10**2.75 times the
largest point distance. For a 360-degree scan the viewpoint usually lies inside the hull of the
flips, so it is no vertex and visibility is simply membership of the hull.

HPR runs per cloud: each cloud is tested against its own and the other sensor's viewpoint
(four hulls per pair), so one cloud never occludes the other; a point is co-visible when it is
visible from both. The score (paper supplement B) of a visible point p comes from the hull of
the run from the other sensor: over p's hull neighbours q_k (the viewpoint excluded), in the
original triangle (c, p, q_k), nu = mean(gamma_k - beta_k) with gamma_k the angle at p and beta_k
the angle at q_k; nu is min-max normalised over all vertices of that hull.
"""

from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial import ConvexHull, QhullError

from fact.content_cache import ContentCache, content_key
from fact.errors import InsufficientOverlap, first_line

HPR_EXPONENT = 2.75  # R = 10**HPR_EXPONENT * max distance to the viewpoint
SCORE_CONSTANT = 0.5  # normalised score when all nu of a hull are equal
# Triangulated output (scipy's default) without qhull's outer-plane check after merging: the same hull, ~13 %
# faster on lidar scans.
QHULL_OPTIONS = "Qt Q5"
OWN_VIEW_CACHE = 16  # HPR runs of clouds from their own sensor kept for reuse (re-scoring an edited edge)


@dataclass
class HullView:
    """The result of one HPR run: visible point indices (sorted) and hull edges between them."""

    visible: np.ndarray  # (V,) int64
    edges: np.ndarray  # (E,2) int64 point indices, each undirected edge once, viewpoint excluded


@dataclass
class PairVisibility:
    """Co-visible masks and co-visibility scores (seen from the other sensor) of both clouds."""

    mask0: np.ndarray  # (N0,) bool
    mask1: np.ndarray  # (N1,) bool
    score0: np.ndarray  # (N0,) float64 in [0,1]; NaN where not visible from the other sensor
    score1: np.ndarray  # (N1,) float64


def spherical_flip(points: np.ndarray, viewpoint: np.ndarray, exponent: float = HPR_EXPONENT) -> np.ndarray:
    """Points flipped about the HPR sphere, relative to the viewpoint (which maps to the origin)."""
    v = np.asarray(points, np.float64) - np.asarray(viewpoint, np.float64)
    n = np.linalg.norm(v, axis=1, keepdims=True)
    R = 10.0**exponent * n.max()
    return v + 2.0 * (R - n) * v / n


def hidden_point_removal(
    points: np.ndarray, viewpoint: np.ndarray, exponent: float = HPR_EXPONENT, edges: bool = True
) -> HullView:
    """Katz HPR from one viewpoint: the visible points and (unless ``edges`` is False) the hull's edges between them."""
    n_all = len(points)
    usable = np.flatnonzero(np.linalg.norm(np.asarray(points, np.float64) - viewpoint, axis=1) > 1e-9)
    if len(usable) < 3:
        raise InsufficientOverlap(
            f"hidden point removal needs at least 3 points away from the viewpoint, got {len(usable)}"
        )
    flipped = np.vstack([spherical_flip(points[usable], viewpoint, exponent), np.zeros((1, 3))])
    try:
        hull = ConvexHull(flipped, qhull_options=QHULL_OPTIONS)
    except (QhullError, ValueError) as exc:
        raise InsufficientOverlap(
            f"the {n_all} points lie on one line or plane with the viewpoint (hidden point removal: {first_line(exc)})"
        ) from None
    apex = len(usable)  # the viewpoint's row in ``flipped``
    vis = hull.vertices[hull.vertices != apex]
    if not edges:
        return HullView(np.sort(usable[vis]), np.zeros((0, 2), np.int64))
    return HullView(np.sort(usable[vis]), usable[_hull_edges(hull, flipped, apex)])


def _hull_edges(hull: ConvexHull, points: np.ndarray, apex: int) -> np.ndarray:
    """Each undirected edge of the hull's triangles once, the apex's left out, in order of (min, max).

    Oriented outward, a closed triangulated surface holds each edge once in each direction: the half-edges
    that go up are every edge once (qhull may merge coplanar facets into several triangles, which keeps that).
    """
    tri = hull.simplices.astype(np.int64)
    a, b, c = points[tri[:, 0]], points[tri[:, 1]], points[tri[:, 2]]
    u, v = b - a, c - a
    side = np.einsum("ij,ij->i", np.cross(u, v), hull.equations[:, :3])
    e = np.concatenate([tri[:, [0, 1]], tri[:, [1, 2]], tri[:, [2, 0]]])
    if (np.abs(side) <= 1e-9 * np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1)).any():
        e = np.unique(np.sort(e, axis=1), axis=0)  # a degenerate triangle has no orientation: the slow way
    else:
        inward = np.tile(side < 0, 3)
        e[inward] = e[inward][:, ::-1]
        e = e[e[:, 0] < e[:, 1]]
    e = e[(e != apex).all(1)]
    return e[np.argsort(e[:, 0] * apex + e[:, 1], kind="stable")]


def covisibility_scores(points: np.ndarray, viewpoint: np.ndarray, view: HullView) -> np.ndarray:
    """Min-max normalised nu per point from one HPR run (NaN for points that are not hull vertices)."""
    p = np.asarray(points, np.float64)
    c = np.asarray(viewpoint, np.float64)
    i, j = view.edges[:, 0], view.edges[:, 1]
    a = np.linalg.norm(p[i] - p[j], axis=1)  # |p q|
    b = np.linalg.norm(p[i] - c, axis=1)  # |c p|, opposite the angle at q
    e = np.linalg.norm(p[j] - c, axis=1)  # |c q|, opposite the angle at p
    ok = a > 0
    a, b, e, i, j = a[ok], b[ok], e[ok], i[ok], j[ok]
    angle_i = np.arccos(np.clip((a**2 + b**2 - e**2) / (2 * a * b), -1.0, 1.0))
    angle_j = np.arccos(np.clip((a**2 + e**2 - b**2) / (2 * a * e), -1.0, 1.0))
    delta = angle_i - angle_j  # gamma - beta for i; its negative for j
    n = len(p)
    total = np.bincount(i, delta, n) - np.bincount(j, delta, n)
    count = np.bincount(i, minlength=n) + np.bincount(j, minlength=n)
    out = np.full(n, np.nan)
    vis = view.visible
    nu = np.where(count[vis] > 0, total[vis] / np.maximum(count[vis], 1), 0.0)
    if len(nu):
        span = nu.max() - nu.min()
        out[vis] = (nu - nu.min()) / span if span > 0 else SCORE_CONSTANT
    return out


def _visible(n: int, view: HullView) -> np.ndarray:
    m = np.zeros(n, bool)
    m[view.visible] = True
    return m


_own_views: ContentCache[HullView] = ContentCache(OWN_VIEW_CACHE)


def own_view(points: np.ndarray, viewpoint: np.ndarray, exponent: float = HPR_EXPONENT) -> HullView:
    """HPR of a cloud from its own sensor (visible points only: no score is taken from it), cached by content:
    it does not change when the estimate does."""
    p = np.ascontiguousarray(points, np.float64)
    key = content_key(p, np.asarray(viewpoint, np.float64), exponent)
    return _own_views.get(key, lambda: hidden_point_removal(p, viewpoint, exponent, edges=False))


def pair_covisibility(
    p0: np.ndarray,
    p1: np.ndarray,
    c0: np.ndarray,
    c1: np.ndarray,
    *,
    p1_own: np.ndarray | None = None,
    exponent: float = HPR_EXPONENT,
    workers: int = 2,
) -> PairVisibility:
    """Co-visibility of two clouds in one frame with sensor positions c0, c1 (four HPR runs).

    The run of P1 from its own sensor is rigid-invariant: given ``p1_own`` (the same points in P1's own
    frame, sensor at the origin) it runs there, and both own-sensor runs come from a cache.
    """
    own1 = (lambda: own_view(p1_own, np.zeros(3), exponent)) if p1_own is not None else \
        (lambda: hidden_point_removal(p1, c1, exponent, edges=False))  # fmt: skip
    # The runs from the other sensor first, one per thread: the own runs are often cached.
    runs = [lambda: hidden_point_removal(p0, c1, exponent), lambda: hidden_point_removal(p1, c0, exponent),
            lambda: own_view(p0, c0, exponent), own1]  # fmt: skip
    # qhull releases the GIL; with more than one core, a thread per run (the cores share them out, no run waits
    # for another to finish).
    with ThreadPoolExecutor(len(runs) if workers > 1 else 1) as ex:
        cross0, cross1, own0, own1 = ex.map(lambda run: run(), runs)

    return PairVisibility(
        mask0=_visible(len(p0), own0) & _visible(len(p0), cross0),
        mask1=_visible(len(p1), own1) & _visible(len(p1), cross1),
        score0=covisibility_scores(p0, c1, cross0),
        score1=covisibility_scores(p1, c0, cross1),
    )
