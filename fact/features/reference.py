"""A straightforward reference implementation of the pair features, for benchmarks and cross-checks.

It follows the paper the direct way: Open3D's hidden point removal per cloud and viewpoint, the
co-visibility score vertex by vertex, dense distances for the neighbourhoods, ``np.cov`` per
neighbourhood and one geomloss call per Sinkhorn divergence (float64, centred on the query point).
It shares only the definitions with the fast pipeline: radius, entropy, FPS, constants, alignment.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np
import open3d as o3d
import torch
from scipy.spatial.distance import cdist

from fact.features.covisibility import HPR_EXPONENT, SCORE_CONSTANT, PairVisibility
from fact.features.local import FEATURE_INDEX, N_FEATURES, SINKHORN_EMPTY, gaussian_entropy, neighbourhood_radius
from fact.features.pair import PairFeatures, align_pair, sample_covisible
from fact.sensors import SensorModel


@contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run a block with n intra-op torch threads (process-wide), then restore the setting.

    Many small ops (one geomloss call per neighbourhood) want n=1: torch's threads spin at every op's
    barrier and slow down many-fold when the cores are shared with other processes.
    """
    old = torch.get_num_threads()
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(old)


def reference_hpr(points: np.ndarray, viewpoint: np.ndarray, exponent: float = HPR_EXPONENT):
    """Open3D HPR: visible point indices and, per visible point, its hull neighbours."""
    pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    radius = 10.0**exponent * np.linalg.norm(points - viewpoint, axis=1).max()
    mesh, pt_map = pc.hidden_point_removal(viewpoint, radius)
    pt_map = np.asarray(pt_map)
    neighbours: dict[int, set[int]] = {int(i): set() for i in pt_map}
    for tri in np.asarray(mesh.triangles):
        a, b, c = (int(pt_map[k]) for k in tri)
        neighbours[a] |= {b, c}
        neighbours[b] |= {a, c}
        neighbours[c] |= {a, b}
    return np.sort(pt_map), neighbours


def reference_scores(points: np.ndarray, viewpoint: np.ndarray, neighbours: dict[int, set[int]]) -> np.ndarray:
    """nu = mean over hull neighbours of (angle at p - angle at q) in triangle (c, p, q), min-max normalised."""
    nu = {}
    for i, nbrs in neighbours.items():
        p, vals = points[i], []
        for j in nbrs:
            q = points[j]
            a, b, e = np.linalg.norm(p - q), np.linalg.norm(viewpoint - p), np.linalg.norm(viewpoint - q)
            if a == 0:
                continue
            gamma = np.arccos(np.clip((a * a + b * b - e * e) / (2 * a * b), -1, 1))
            beta = np.arccos(np.clip((a * a + e * e - b * b) / (2 * a * e), -1, 1))
            vals.append(gamma - beta)
        nu[i] = np.mean(vals) if vals else 0.0
    out = np.full(len(points), np.nan)
    idx = np.fromiter(nu.keys(), np.int64, len(nu))
    val = np.fromiter(nu.values(), np.float64, len(nu))
    span = val.max() - val.min()
    out[idx] = (val - val.min()) / span if span > 0 else SCORE_CONSTANT
    return out


def reference_covisibility(p0, p1, c0, c1, exponent: float = HPR_EXPONENT) -> PairVisibility:
    """Co-visible masks and scores by four Open3D HPR runs."""
    masks, scores = [], []
    for pts, own, other in ((p0, c0, c1), (p1, c1, c0)):
        vis_own, _ = reference_hpr(pts, own, exponent)
        vis_other, nbrs = reference_hpr(pts, other, exponent)
        m = np.zeros(len(pts), bool)
        m[np.intersect1d(vis_own, vis_other)] = True
        masks.append(m)
        scores.append(reference_scores(pts, other, nbrs))
    return PairVisibility(masks[0], masks[1], scores[0], scores[1])


def _reference_row(p, origin, score, union, side, n_own, radius, loss) -> np.ndarray:
    """The eight features of one sample p from dense distances, np.cov and one geomloss call."""
    inside = cdist(p[None], union)[0] <= radius
    joint, own = union[inside], union[inside & (side == origin)]
    h = [gaussian_entropy(np.cov(s.T) if len(s) >= 2 else np.zeros((3, 3))) for s in (joint, own)]
    x, y = union[inside & (side == 0)] - p, union[inside & (side == 1)] - p
    f = np.empty(N_FEATURES)
    f[FEATURE_INDEX["origin"]] = origin
    f[FEATURE_INDEX["entropy_joint"]], f[FEATURE_INDEX["entropy_own"]] = h
    f[FEATURE_INDEX["sinkhorn"]] = (
        loss(torch.from_numpy(x), torch.from_numpy(y)).item() if len(x) and len(y) else SINKHORN_EMPTY
    )
    f[FEATURE_INDEX["covisibility_score"]] = score
    f[FEATURE_INDEX["count_ratio_joint"]] = len(joint) / len(union)
    f[FEATURE_INDEX["count_ratio_own"]] = len(own) / n_own
    f[FEATURE_INDEX["range"]] = np.linalg.norm(p)
    return f


def reference_pair_features(
    target_pts: np.ndarray,
    source_pts: np.ndarray,
    T_target_source: np.ndarray,
    sensor: SensorModel,
    *,
    n_samples: int = 1024,
    seed: int = 0,
    blur: float = 0.05,
    scaling: float = 0.5,
    hpr_exponent: float = HPR_EXPONENT,
) -> PairFeatures:
    """The exact features of ``extract_pair_features``, computed the slow, direct way."""
    from geomloss import SamplesLoss

    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    pair = align_pair(target_pts, source_pts, T_target_source, sensor)
    vis = reference_covisibility(pair.p0, pair.p1, pair.c0, pair.c1, hpr_exponent)
    s0, s1 = sample_covisible(vis, pair, n_samples, rng)
    t1 = time.perf_counter()

    clouds = (pair.p0[vis.mask0], pair.p1[vis.mask1])
    union = np.vstack(clouds)
    side = np.r_[np.zeros(len(clouds[0]), int), np.ones(len(clouds[1]), int)]
    loss = SamplesLoss("sinkhorn", p=2, blur=blur, scaling=scaling, debias=True, backend="tensorized")
    rows = []
    with torch_threads(1):
        for origin, pts, samples, scores, c_own, c_other in (
            (0, pair.p0, s0, vis.score0, pair.c0, pair.c1),
            (1, pair.p1, s1, vis.score1, pair.c1, pair.c0),
        ):
            for k in samples:
                d_own, d_other = np.linalg.norm(pts[k] - c_own), np.linalg.norm(pts[k] - c_other)
                r = neighbourhood_radius(d_own, d_other, sensor.vertical_resolution_rad)
                rows.append(_reference_row(pts[k], origin, scores[k], union, side, len(clouds[origin]), r, loss))
    t2 = time.perf_counter()
    return PairFeatures(
        coords=np.vstack([pair.p0[s0], pair.p1[s1]]).astype(np.float32),
        features=np.array(rows).astype(np.float32),
        kept0=pair.kept0,
        kept1=pair.kept1,
        covisible0=vis.mask0,
        covisible1=vis.mask1,
        score0=vis.score0,
        score1=vis.score1,
        samples0=s0,
        samples1=s1,
        timings={"covisibility+fps": t1 - t0, "features": t2 - t1, "total": t2 - t0},
    )
