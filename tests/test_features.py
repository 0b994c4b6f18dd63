import numpy as np
import pytest
from scipy.spatial.distance import cdist, pdist
from scipy.spatial.transform import Rotation

from fact.errors import FactError
from fact.features.local import (
    COV_EIG_FLOOR,
    ENTROPY_FLOOR,
    FEATURE_INDEX,
    FEATURE_NAMES,
    N_FEATURES,
    gaussian_entropy,
    neighbourhood_radius,
    segment_covariances,
)
from fact.features.sampling import farthest_point_sampling
from fact.sensors import HDL32E

LN_2PIE = np.log(2 * np.pi * np.e)


def test_feature_order_is_the_papers():
    assert FEATURE_NAMES == (
        "origin",
        "entropy_joint",
        "entropy_own",
        "sinkhorn",
        "covisibility_score",
        "count_ratio_joint",
        "count_ratio_own",
        "range",
    )
    assert N_FEATURES == 8 and [FEATURE_INDEX[n] for n in FEATURE_NAMES] == list(range(8))


def test_radius_formula_by_hand():
    alpha = HDL32E.vertical_resolution_rad
    # d = d~: sqrt(2) sin(5a) d^2 / (sqrt(2) d) = d sin(5a)
    assert neighbourhood_radius(20.0, 20.0, alpha) == pytest.approx(20.0 * np.sin(5 * alpha))
    d, dt = 12.0, 30.0
    want = np.sqrt(2) * np.sin(5 * alpha) * d * dt / np.hypot(d, dt)
    assert neighbourhood_radius(d, dt, alpha) == pytest.approx(want)
    assert neighbourhood_radius(dt, d, alpha) == pytest.approx(want)  # symmetric in the two sensors
    assert neighbourhood_radius(d, dt, alpha, k=1, r_min=0.0) == pytest.approx(want * np.sin(alpha) / np.sin(5 * alpha))


def test_radius_clipping():
    alpha = HDL32E.vertical_resolution_rad
    r = neighbourhood_radius(np.array([0.0, 1.0, 10.0, 500.0]), np.array([0.0, 1.0, 300.0, 500.0]), alpha)
    assert r[0] == 0.5 and r[1] == 0.5 and r[3] == 7.5
    assert 0.5 < r[2] < 7.5


def test_plane_entropy():
    rng = np.random.default_rng(0)
    a, sigma, n = 2.0, 0.01, 40000
    pts = np.c_[rng.uniform(0, a, (n, 2)), rng.normal(0, sigma, n)]
    pts = pts @ Rotation.from_rotvec([0.3, -0.5, 0.9]).as_matrix().T + [5.0, -2.0, 1.0]
    want = 0.5 * np.log((2 * np.pi * np.e) ** 3 * (a**2 / 12) ** 2 * sigma**2)
    assert gaussian_entropy(np.cov(pts.T)) == pytest.approx(want, abs=0.02)


def test_gaussian_blob_entropy():
    rng = np.random.default_rng(1)
    R = Rotation.from_rotvec([1.0, 0.2, -0.4]).as_matrix()
    Sigma = R @ np.diag([1.0, 4.0, 0.25]) @ R.T
    pts = rng.multivariate_normal([3.0, 0.0, -1.0], Sigma, size=40000)
    want = 0.5 * (3 * LN_2PIE + np.log(np.linalg.det(Sigma)))
    assert gaussian_entropy(np.cov(pts.T)) == pytest.approx(want, abs=0.02)
    assert gaussian_entropy(Sigma) == pytest.approx(want, abs=1e-12)


def test_degenerate_neighbourhoods_use_the_eigenvalue_floor():
    assert ENTROPY_FLOOR == pytest.approx(0.5 * (3 * LN_2PIE + 3 * np.log(COV_EIG_FLOOR)))
    assert gaussian_entropy(np.zeros((3, 3))) == ENTROPY_FLOOR  # empty or one point
    two = np.array([[0.0, 0.0, 0.0], [0.3, 0.0, 0.0]])  # one direction of variance 0.3^2 / 2
    want2 = 0.5 * (3 * LN_2PIE + np.log(0.045) + 2 * np.log(COV_EIG_FLOOR))
    assert gaussian_entropy(np.cov(two.T)) == pytest.approx(want2)
    three = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])  # planar: one zero eigenvalue
    lam = np.linalg.eigvalsh(np.cov(three.T))[1:]
    assert gaussian_entropy(np.cov(three.T)) == pytest.approx(
        0.5 * (3 * LN_2PIE + np.log(lam).sum() + np.log(COV_EIG_FLOOR))
    )
    assert np.isfinite(gaussian_entropy(np.cov(three.T)))


def test_segment_covariances_match_np_cov():
    rng = np.random.default_rng(2)
    counts = np.array([1, 2, 3, 10, 50])
    v = rng.normal(size=(counts.sum(), 3))
    w = rng.random(len(v)) < 0.6
    w[0] = False  # first segment: no member under the weights
    starts = np.r_[0, np.cumsum(counts)[:-1]]
    n, cov = segment_covariances(v, starts)
    nw, covw = segment_covariances(v, starts, w)
    np.testing.assert_array_equal(n, counts)
    for k, (s, c) in enumerate(zip(starts, counts)):
        seg, segw = v[s : s + c], v[s : s + c][w[s : s + c]]
        np.testing.assert_allclose(cov[k], np.cov(seg.T) if c >= 2 else 0.0, atol=1e-12)
        assert nw[k] == len(segw)
        np.testing.assert_allclose(covw[k], np.cov(segw.T) if len(segw) >= 2 else 0.0, atol=1e-12)


def greedy_fps(points, k, start):
    chosen = [start]
    for _ in range(k - 1):
        d = cdist(points, points[chosen]).min(1)
        chosen.append(int(np.argmax(d)))
    return np.array(chosen)


def test_fps_matches_the_greedy_definition():
    pts = np.random.default_rng(3).normal(size=(500, 3))
    np.testing.assert_array_equal(farthest_point_sampling(pts, 40, start=7), greedy_fps(pts, 40, 7))


def test_fps_spread_max_min_property():
    # The selection's smallest pairwise distance is at least its covering radius of all points.
    pts = np.random.default_rng(4).uniform(0, 10, size=(3000, 3))
    idx = farthest_point_sampling(pts, 64, start=0)
    assert len(np.unique(idx)) == 64
    covering = cdist(pts, pts[idx]).min(1).max()
    assert pdist(pts[idx]).min() >= covering
    rand = np.random.default_rng(5).choice(len(pts), 64, replace=False)
    assert pdist(pts[idx]).min() > pdist(pts[rand]).min()


def test_fps_with_too_few_points_repeats_cyclically():
    pts = np.random.default_rng(6).normal(size=(10, 3))
    idx = farthest_point_sampling(pts, 25, start=3)
    assert len(idx) == 25 and idx[0] == 3
    assert sorted(idx[:10]) == list(range(10))
    np.testing.assert_array_equal(idx[10:20], idx[:10])
    np.testing.assert_array_equal(idx[20:], idx[:5])
    np.testing.assert_array_equal(idx[:10], farthest_point_sampling(pts, 10, start=3))


def test_fps_errors():
    with pytest.raises(FactError):
        farthest_point_sampling(np.zeros((0, 3)), 4)
    with pytest.raises(ValueError):
        farthest_point_sampling(np.zeros((3, 3)), 4, start=3)
