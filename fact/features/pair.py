"""The per-pair feature pipeline: co-visibility, FPS and the eight local features of each sample.

Everything is computed in the aligned frame (the target's sensor frame, P1 mapped by the ESTIMATED
T_0_1), with the second viewpoint at the estimate's translation. Neighbourhoods are balls of
radius r (inclusive) in the full co-visible clouds around the 2 x n_samples FPS samples.

Conventions: FPS starts at a seeded random co-visible point and repeats cyclically when a cloud has
fewer co-visible points than n_samples; entropies use the sample covariance (ddof=1) with
eigenvalues floored at COV_EIG_FLOOR (so 1-3 point neighbourhoods are finite); the Sinkhorn
feature is SINKHORN_EMPTY when the neighbourhood holds no point of one cloud; "range" is the
distance to the target sensor (the aligned frame's origin) for points of both clouds.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from scipy.spatial import cKDTree

from fact.errors import FactError, InsufficientOverlap
from fact.features.covisibility import HPR_EXPONENT, PairVisibility, pair_covisibility
from fact.features.local import (
    FEATURE_INDEX,
    N_FEATURES,
    SINKHORN_EMPTY,
    gaussian_entropy,
    neighbourhood_radius,
    segment_covariances,
)
from fact.features.moving import MovingRule, moving_points
from fact.features.sampling import farthest_point_sampling
from fact.features.sinkhorn import sinkhorn_divergences
from fact.geometry import transform_points
from fact.io.scene import Edge, Scene
from fact.sensors import SensorModel


@dataclass
class PairFeatures:
    """Network input of one pair plus the diagnostics the viewer shows.

    Index conventions: ``kept*`` index the original scan points (those at least min_range_m from
    their sensor); masks and scores run over the kept points; ``samples*`` index the kept points.
    Rows 0..n-1 of coords/features are P0's samples, rows n..2n-1 P1's.
    """

    coords: np.ndarray  # (2n,3) float32, aligned frame
    features: np.ndarray  # (2n,8) float32, columns FEATURE_NAMES
    kept0: np.ndarray
    kept1: np.ndarray
    covisible0: np.ndarray  # (len(kept0),) bool
    covisible1: np.ndarray
    score0: np.ndarray  # (len(kept0),) score seen from sensor 1, NaN where not visible from it
    score1: np.ndarray
    samples0: np.ndarray  # (n,) indices into the kept points of P0
    samples1: np.ndarray
    timings: dict[str, float] = field(default_factory=dict)  # seconds per stage, and "total"
    # (len(kept0),) bool: points the moving-object rule flags (they leave the co-visible set); None: the rule off
    moving0: np.ndarray | None = None
    moving1: np.ndarray | None = None

    @property
    def scan_samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Sample indices into the original target and source scans."""
        return self.kept0[self.samples0], self.kept1[self.samples1]


@dataclass
class AlignedPair:
    """Both clouds after the min-range drop, in the target frame, with both (estimated) sensor positions."""

    p0: np.ndarray  # (N0,3) float64
    p1: np.ndarray  # (N1,3) float64, mapped by the estimate
    kept0: np.ndarray
    kept1: np.ndarray
    c0: np.ndarray
    c1: np.ndarray


def align_pair(
    target_pts: np.ndarray,
    source_pts: np.ndarray,
    T_target_source: np.ndarray,
    sensor: SensorModel,
    max_points: int | None = None,
) -> AlignedPair:
    """Drop points within sensor.min_range_m of their own sensor, then map the source by the estimate.

    With ``max_points``, a larger cloud keeps a random subset of that many points, the same subset of a scan in
    every pair (seeded by its size), so that its own-sensor HPR run is reused.
    """
    kept = []
    for pts in (target_pts, source_pts):
        pts = np.asarray(pts)
        if pts.ndim != 2 or pts.shape[1] < 3:
            raise FactError(f"points must be (N,3), got {pts.shape}")
        d = np.linalg.norm(pts[:, :3].astype(np.float64), axis=1)
        k = np.flatnonzero(np.isfinite(d) & (d >= sensor.min_range_m))
        if max_points is not None and len(k) > max_points:
            k = np.sort(np.random.default_rng(len(k)).choice(k, max_points, replace=False))
        kept.append(k)
    T = np.asarray(T_target_source, np.float64)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise FactError(f"T_target_source must be a finite 4x4 transform, got shape {T.shape}")
    p0 = np.asarray(target_pts, np.float64)[kept[0], :3]
    p1 = transform_points(T, np.asarray(source_pts, np.float64)[kept[1], :3])
    return AlignedPair(p0, p1, kept[0], kept[1], np.zeros(3), T[:3, 3].copy())


def check_overlap(vis: PairVisibility, pair: AlignedPair, max_range_m: float, min_covisible: int) -> None:
    """InsufficientOverlap where a cloud has fewer than ``min_covisible`` co-visible points that the other sensor
    could also have measured (within its max range; HPR alone knows no range)."""
    n = [int((m & (np.linalg.norm(p - c, axis=1) <= max_range_m)).sum())
         for m, p, c in ((vis.mask0, pair.p0, pair.c1), (vis.mask1, pair.p1, pair.c0))]  # fmt: skip
    if min(n) < max(min_covisible, 1):
        raise InsufficientOverlap(f"{n[0]} co-visible points in the target and {n[1]} in the source "
                                  f"(FACT needs {max(min_covisible, 1)} in each)")  # fmt: skip


def sample_covisible(
    vis: PairVisibility, pair: AlignedPair, n_samples: int, rng: np.random.Generator, workers: int = 2
) -> list[np.ndarray]:
    """FPS of n_samples co-visible points per cloud (random start); indices into the kept points."""
    covs = [np.flatnonzero(vis.mask0), np.flatnonzero(vis.mask1)]
    if min(len(c) for c in covs) == 0:
        raise InsufficientOverlap("a cloud of the pair has no co-visible points")
    starts = [int(rng.integers(len(c))) for c in covs]
    jobs = [(pts[c], s) for pts, c, s in zip((pair.p0, pair.p1), covs, starts)]
    with ThreadPoolExecutor(max(1, min(workers, 2))) as ex:
        picks = list(ex.map(lambda job: farthest_point_sampling(job[0], n_samples, job[1]), jobs))
    return [c[p] for c, p in zip(covs, picks)]


def ball_neighbourhoods(points: np.ndarray, queries: np.ndarray, radii: np.ndarray, workers: int = 2):
    """Points within radii[k] (inclusive) of each query: flat indices (ascending per query), segment ids, starts."""
    lists = cKDTree(points).query_ball_point(queries, radii, workers=workers, return_sorted=True)
    counts = np.fromiter((len(x) for x in lists), np.int64, len(lists))
    flat = np.concatenate([np.asarray(x, np.int64) for x in lists]) if len(lists) else np.zeros(0, np.int64)
    return flat, np.repeat(np.arange(len(queries)), counts), np.r_[0, np.cumsum(counts)[:-1]]


def cap_segments(seg: np.ndarray, side: np.ndarray, cap: int, rng: np.random.Generator) -> np.ndarray:
    """Mask keeping a seeded random subset of at most ``cap`` entries per (segment, side) group."""
    group = seg.astype(np.int64) * 2 + side
    order = np.lexsort((rng.random(len(seg)), group))
    g = group[order]
    first = np.r_[0, np.flatnonzero(np.diff(g)) + 1]
    rank = np.arange(len(g)) - np.repeat(first, np.diff(np.r_[first, len(g)]))
    keep = np.zeros(len(seg), bool)
    keep[order] = rank < cap
    return keep


def extract_pair_features(
    target_pts: np.ndarray,
    source_pts: np.ndarray,
    T_target_source: np.ndarray,
    sensor: SensorModel,
    *,
    n_samples: int = 1024,
    seed: int | np.random.Generator = 0,
    sinkhorn_max_points: int | None = None,
    max_points: int | None = None,
    min_covisible: int = 1,
    sinkhorn_precision: Literal["float32", "float64"] = "float32",
    blur: float = 0.05,
    scaling: float = 0.5,
    hpr_exponent: float = HPR_EXPONENT,
    moving: dict | None = None,
    workers: int = 2,
) -> PairFeatures:
    """Features of a registered pair: target P0 and source P1 in their own sensor frames, estimate T_0_1.

    ``sinkhorn_max_points`` caps each side of a Sinkhorn neighbourhood by a seeded random subset
    (None: exact); ``max_points`` caps each cloud (see align_pair; None: every point). A pair with fewer than
    ``min_covisible`` co-visible points in a cloud (check_overlap), or whose points lie on one plane or line with a viewpoint,
    raises InsufficientOverlap; points with non-finite coordinates are dropped like those within min range.
    ``sinkhorn_precision="float64"`` reproduces geomloss in double precision (float32
    differs by ~1e-6 relative). ``moving`` (MovingRule's fields; None: off) takes the
    points of moving objects and their shadows out of the co-visible sets (fact.features.moving). ``workers``
    threads share the work. Deterministic for a fixed seed.
    """
    if n_samples < 1:
        raise FactError(f"n_samples must be positive, got {n_samples}")
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    timings: dict[str, float] = {}
    clock = [time.perf_counter()]

    def lap(name: str) -> None:
        now = time.perf_counter()
        timings[name] = now - clock[0]
        clock[0] = now

    t_start = clock[0]
    pair = align_pair(target_pts, source_pts, T_target_source, sensor, max_points)
    lap("align")
    p1_own = np.asarray(source_pts, np.float64)[pair.kept1, :3]
    vis = pair_covisibility(pair.p0, pair.p1, pair.c0, pair.c1, p1_own=p1_own, exponent=hpr_exponent, workers=workers)
    lap("covisibility")
    gone0 = gone1 = None
    if moving is not None:
        gone0, gone1 = moving_points(pair.p0, pair.p1, pair.c0, pair.c1, sensor, MovingRule(**moving))
        vis.mask0 &= ~gone0
        vis.mask1 &= ~gone1
        lap("moving")
    check_overlap(vis, pair, sensor.max_range_m, min_covisible)
    s0, s1 = sample_covisible(vis, pair, n_samples, rng, workers)
    lap("fps")

    cov0, cov1 = np.flatnonzero(vis.mask0), np.flatnonzero(vis.mask1)
    union = np.vstack([pair.p0[cov0], pair.p1[cov1]])
    side_of = np.r_[np.zeros(len(cov0), np.int8), np.ones(len(cov1), np.int8)]
    q = np.vstack([pair.p0[s0], pair.p1[s1]])
    origin = np.r_[np.zeros(n_samples, np.int8), np.ones(n_samples, np.int8)]
    r = neighbourhood_radius(
        np.linalg.norm(q - pair.c0, axis=1), np.linalg.norm(q - pair.c1, axis=1), sensor.vertical_resolution_rad
    )
    flat, seg, starts = ball_neighbourhoods(union, q, r, workers)
    v = union[flat] - q[seg]  # centred on the query point
    side = side_of[flat]
    lap("neighbours")

    n_joint, cov_joint = segment_covariances(v, starts)
    n_own, cov_own = segment_covariances(v, starts, side == origin[seg])
    h = gaussian_entropy(np.concatenate([cov_joint, cov_own]))
    lap("entropy")

    use = np.ones(len(flat), bool) if sinkhorn_max_points is None else cap_segments(seg, side, sinkhorn_max_points, rng)
    in0, in1 = use & (side == 0), use & (side == 1)
    sk = sinkhorn_divergences(
        v[in0], np.bincount(seg[in0], minlength=len(q)), v[in1], np.bincount(seg[in1], minlength=len(q)),
        blur=blur, scaling=scaling, dtype=np.dtype(sinkhorn_precision), empty_value=SINKHORN_EMPTY, workers=workers,
    )  # fmt: skip
    lap("sinkhorn")

    F = np.empty((len(q), N_FEATURES), np.float64)
    F[:, FEATURE_INDEX["origin"]] = origin
    F[:, FEATURE_INDEX["entropy_joint"]] = h[: len(q)]
    F[:, FEATURE_INDEX["entropy_own"]] = h[len(q) :]
    F[:, FEATURE_INDEX["sinkhorn"]] = sk
    F[:, FEATURE_INDEX["covisibility_score"]] = np.r_[vis.score0[s0], vis.score1[s1]]
    F[:, FEATURE_INDEX["count_ratio_joint"]] = n_joint / len(union)
    F[:, FEATURE_INDEX["count_ratio_own"]] = n_own / np.where(origin == 0, len(cov0), len(cov1))
    F[:, FEATURE_INDEX["range"]] = np.linalg.norm(q, axis=1)
    lap("assemble")
    timings["total"] = time.perf_counter() - t_start
    return PairFeatures(
        coords=q.astype(np.float32),
        features=F.astype(np.float32),
        kept0=pair.kept0,
        kept1=pair.kept1,
        covisible0=vis.mask0,
        covisible1=vis.mask1,
        score0=vis.score0,
        score1=vis.score1,
        samples0=s0,
        samples1=s1,
        timings=timings,
        moving0=gone0,
        moving1=gone1,
    )


def edge_features(scene: Scene, edge: Edge, **options) -> PairFeatures:
    """Features of a pose-graph edge from its two scans and its estimated T_i_j (never the ground truth)."""
    target, source = scene.scans[edge.target], scene.scans[edge.source]
    return extract_pair_features(target.points, source.points, edge.T, scene.sensor, **options)
