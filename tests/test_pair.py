import numpy as np
import pytest

from fact.errors import FactError
from fact.features.covisibility import pair_covisibility
from fact.features.local import ENTROPY_FLOOR, FEATURE_INDEX, SINKHORN_EMPTY, neighbourhood_radius
from fact.features.pair import edge_features, extract_pair_features
from fact.features.reference import reference_pair_features
from fact.geometry import from_xyz_rpy, invert, make_T, relative, transform_points
from fact.io.scene import Edge, Scan, Scene
from fact.sensors import HDL32E, SensorModel

SENSOR = SensorModel(
    "test16", beams=16, elevation_min_rad=np.deg2rad(-25.0), elevation_max_rad=np.deg2rad(8.0), azimuth_steps=360
)
BOXES = [((4.0, 3.0, 0.0), (8.0, 5.0, 1.5)), ((-9.0, -6.0, 0.0), (-7.0, -3.0, 3.0))]  # (lo, hi) corners
WALLS_Y = (8.0, -8.0)


def cast(T_world_sensor, rng, noise=0.01, max_range=45.0):
    """A small lidar: a street of ground z=0, walls y=+-8 and two boxes, hit analytically."""
    el = SENSOR.elevations()
    az = 2 * np.pi * np.arange(SENSOR.azimuth_steps) / SENSOR.azimuth_steps
    d = np.stack(
        np.broadcast_arrays(np.cos(az)[:, None] * np.cos(el), np.sin(az)[:, None] * np.cos(el), np.sin(el)), -1
    )
    d = d.reshape(-1, 3) @ T_world_sensor[:3, :3].T
    o = T_world_sensor[:3, 3]
    t = np.full(len(d), np.inf)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(d[:, 2] < 0, -o[2] / d[:, 2], t)
        for y in WALLS_Y:
            tw = (y - o[1]) / d[:, 1]
            hit = o + tw[:, None] * d
            ok = (tw > 0) & (hit[:, 2] >= 0) & (hit[:, 2] <= 10) & (np.abs(hit[:, 0]) <= 60)
            t = np.where(ok & (tw < t), tw, t)
        for lo, hi in BOXES:
            t1, t2 = (np.array(lo) - o) / d, (np.array(hi) - o) / d
            near, far = np.nanmax(np.minimum(t1, t2), 1), np.nanmin(np.maximum(t1, t2), 1)
            ok = (far >= near) & (near > 0)
            t = np.where(ok & (near < t), near, t)
    keep = t < max_range
    r = t[keep] + rng.normal(0, noise, keep.sum())
    world = o + r[:, None] * d[keep]
    return transform_points(invert(T_world_sensor), world).astype(np.float32)


@pytest.fixture(scope="module")
def street():
    rng = np.random.default_rng(0)
    T_w0 = from_xyz_rpy(0.0, 0.0, 1.8, 0.0, 0.0, 0.0)
    T_w1 = from_xyz_rpy(3.0, 0.4, 1.8, 0.0, 0.0, 0.08)
    return cast(T_w0, rng), cast(T_w1, rng), relative(T_w0, T_w1)


def features(street, **kw):
    p0, p1, T = street
    kw.setdefault("n_samples", 128)
    return extract_pair_features(p0, p1, T, SENSOR, **kw)


def test_shapes_dtypes_and_index_maps(street):
    p0, p1, T = street
    near = np.array([[0.5, 0.2, -0.3], [1.0, -0.9, 0.1]], np.float32)  # within 1.5 m: dropped
    pf = extract_pair_features(np.vstack([near, p0]), p1, T, SENSOR, n_samples=128)
    assert pf.coords.shape == (256, 3) and pf.coords.dtype == np.float32
    assert pf.features.shape == (256, 8) and pf.features.dtype == np.float32
    assert np.isfinite(pf.features).all()
    np.testing.assert_array_equal(pf.kept0, np.arange(2, len(p0) + 2))
    assert pf.covisible0.shape == pf.score0.shape == pf.kept0.shape and pf.covisible0.dtype == bool
    assert pf.covisible1.shape == pf.score1.shape == pf.kept1.shape
    assert pf.covisible0[pf.samples0].all() and pf.covisible1[pf.samples1].all()
    i0, i1 = pf.scan_samples
    np.testing.assert_allclose(pf.coords[:128], np.vstack([near, p0])[i0], atol=1e-6)
    np.testing.assert_allclose(pf.coords[128:], transform_points(T, p1[i1].astype(np.float64)), atol=1e-5)
    np.testing.assert_array_equal(pf.features[:, FEATURE_INDEX["origin"]], np.r_[np.zeros(128), np.ones(128)])
    np.testing.assert_allclose(pf.features[:, FEATURE_INDEX["range"]], np.linalg.norm(pf.coords, axis=1), rtol=1e-6)
    score = pf.features[:, FEATURE_INDEX["covisibility_score"]]
    assert ((score >= 0) & (score <= 1)).all()
    for stage in ("align", "covisibility", "fps", "neighbours", "entropy", "sinkhorn", "total"):
        assert pf.timings[stage] >= 0


def test_deterministic_for_a_seed(street):
    a, b, c = features(street, seed=3), features(street, seed=3), features(street, seed=4)
    np.testing.assert_array_equal(a.features, b.features)
    np.testing.assert_array_equal(a.coords, b.coords)
    assert not np.array_equal(a.samples0, c.samples0)


def test_second_viewpoint_is_the_estimate(street):
    p0, p1, T = street
    pf = features(street)
    p1_aligned = transform_points(T, p1[pf.kept1].astype(np.float64))
    vis = pair_covisibility(p0[pf.kept0].astype(np.float64), p1_aligned, np.zeros(3), T[:3, 3])
    np.testing.assert_array_equal(pf.covisible1, vis.mask1)
    np.testing.assert_array_equal(pf.score0, vis.score0)


def test_ground_truth_never_enters(street):
    p0, p1, T = street
    scans = [Scan(p0), Scan(p1)]
    poses = np.stack([np.eye(4), T])
    edge = Edge(0, 1, T @ from_xyz_rpy(0.1, 0.0, 0.0, 0.0, 0.0, 0.01))  # a misaligned estimate
    gt_a = poses
    gt_b = np.stack([np.eye(4), T @ make_T(t=[0.7, -0.3, 0.1])])
    fa = edge_features(Scene(scans, poses, [edge], SENSOR, gt_poses=gt_a), edge, n_samples=64)
    fb = edge_features(Scene(scans, poses, [edge], SENSOR, gt_poses=gt_b), edge, n_samples=64)
    np.testing.assert_array_equal(fa.features, fb.features)
    np.testing.assert_array_equal(fa.covisible1, fb.covisible1)


def test_count_ratios_by_brute_force(street):
    p0, p1, T = street
    pf = features(street, n_samples=32)
    clouds = [
        p0[pf.kept0][pf.covisible0].astype(np.float64),
        transform_points(T, p1[pf.kept1][pf.covisible1].astype(np.float64)),
    ]
    n_all = len(clouds[0]) + len(clouds[1])
    c1 = T[:3, 3]
    for row in range(0, 64, 7):
        q, own = pf.coords[row].astype(np.float64), int(pf.features[row, 0])
        q = clouds[own][np.argmin(np.linalg.norm(clouds[own] - q, axis=1))]  # the exact sample
        r = neighbourhood_radius(np.linalg.norm(q), np.linalg.norm(q - c1), SENSOR.vertical_resolution_rad)
        counts = [(np.linalg.norm(c - q, axis=1) <= r).sum() for c in clouds]
        assert pf.features[row, FEATURE_INDEX["count_ratio_joint"]] == pytest.approx(sum(counts) / n_all)
        assert pf.features[row, FEATURE_INDEX["count_ratio_own"]] == pytest.approx(counts[own] / len(clouds[own]))


def test_fewer_covisible_points_than_samples_repeat(street):
    p0, p1, T = street
    small = p0[np.linalg.norm(p0, axis=1) > 1.5][::40]
    pf = extract_pair_features(small, p1, T, SENSOR, n_samples=len(small) + 10)
    n_cov = pf.covisible0.sum()
    assert n_cov < len(small) + 10
    assert sorted(pf.samples0[:n_cov]) == list(np.flatnonzero(pf.covisible0))
    np.testing.assert_array_equal(pf.samples0[n_cov : 2 * n_cov], pf.samples0[: len(pf.samples0) - n_cov])
    np.testing.assert_array_equal(pf.features[n_cov], pf.features[0])


def test_no_covisible_points_is_an_error(street):
    p0, p1, T = street
    with pytest.raises(FactError):
        extract_pair_features(p0[:0], p1, T, SENSOR, n_samples=8)


def test_sinkhorn_constant_where_the_other_cloud_is_absent(street):
    p0, p1, T = street
    only_ground = p1[(p1[:, 2] < -1.7)]  # the source saw nothing but the ground
    pf = extract_pair_features(p0, only_ground, T, SENSOR, n_samples=128)
    f = pf.features[:128]
    absent = f[:, FEATURE_INDEX["count_ratio_joint"]] * (pf.covisible0.sum() + pf.covisible1.sum())
    absent = np.isclose(absent, f[:, FEATURE_INDEX["count_ratio_own"]] * pf.covisible0.sum(), rtol=1e-4)
    assert absent.any()
    np.testing.assert_array_equal(f[absent, FEATURE_INDEX["sinkhorn"]], SINKHORN_EMPTY)
    assert (f[~absent, FEATURE_INDEX["sinkhorn"]] >= 0).all()


def test_an_isolated_point_is_a_one_point_neighbourhood(street):
    p0, p1, T = street
    lone = np.array([[2.0, 1.0, 30.0]], np.float32)  # high above the street: nothing within 7.5 m
    pf = extract_pair_features(np.vstack([p0, lone]), p1, T, SENSOR, n_samples=64)
    k = len(p0) - np.count_nonzero(np.linalg.norm(p0, axis=1) < SENSOR.min_range_m)  # its kept index
    assert pf.covisible0[k] and k in pf.samples0  # an extreme point: visible, and FPS takes it
    f = pf.features[list(pf.samples0).index(k)]
    assert f[FEATURE_INDEX["entropy_own"]] == f[FEATURE_INDEX["entropy_joint"]] == np.float32(ENTROPY_FLOOR)
    assert f[FEATURE_INDEX["count_ratio_own"]] == np.float32(1 / pf.covisible0.sum())
    assert f[FEATURE_INDEX["sinkhorn"]] == SINKHORN_EMPTY


def test_sinkhorn_is_zero_for_a_scan_with_itself_and_grows_when_misaligned(street):
    p0 = street[0]
    sk = FEATURE_INDEX["sinkhorn"]
    same = extract_pair_features(p0, p0, np.eye(4), SENSOR, n_samples=128).features[:, sk]
    assert np.abs(same).max() < 1e-5  # every neighbourhood holds the same points from both clouds
    moved = extract_pair_features(p0, p0, make_T(t=[0.3, 0.2, 0.0]), SENSOR, n_samples=128).features[:, sk]
    assert np.median(moved[moved >= 0]) > 0.02


def test_sinkhorn_cap_changes_only_the_sinkhorn_feature(street):
    exact = features(street, n_samples=64)
    capped = features(street, n_samples=64, sinkhorn_max_points=16)
    again = features(street, n_samples=64, sinkhorn_max_points=16)
    np.testing.assert_array_equal(capped.features, again.features)
    sk = FEATURE_INDEX["sinkhorn"]
    others = [i for i in range(8) if i != sk]
    np.testing.assert_array_equal(capped.features[:, others], exact.features[:, others])
    assert not np.array_equal(capped.features[:, sk], exact.features[:, sk])


def test_point_cap_keeps_a_fixed_subset_per_scan(street):
    p0, p1, _ = street
    n = min(len(p0), len(p1)) // 2
    f = features(street, max_points=n)
    assert len(f.kept0) == len(f.kept1) == n and len(np.unique(f.kept0)) == n
    np.testing.assert_array_equal(f.kept0, np.sort(f.kept0))
    # the same scan keeps the same points in another pair (its own-sensor HPR run is reused)
    g = extract_pair_features(p0, p0, np.eye(4), SENSOR, n_samples=128, max_points=n)
    np.testing.assert_array_equal(g.kept0, f.kept0)
    np.testing.assert_array_equal(g.kept1, f.kept0)
    full = features(street)
    assert len(full.kept0) > n and features(street, max_points=len(p0) + len(p1)).kept0.tolist() == full.kept0.tolist()


def test_matches_the_reference_pipeline(street):
    p0, p1, T = street
    T_est = T @ from_xyz_rpy(0.2, -0.1, 0.0, 0.0, 0.0, 0.02)
    fast = extract_pair_features(p0, p1, T_est, SENSOR, n_samples=40, seed=5)
    ref = reference_pair_features(p0, p1, T_est, SENSOR, n_samples=40, seed=5)
    np.testing.assert_array_equal(fast.covisible0, ref.covisible0)
    np.testing.assert_array_equal(fast.covisible1, ref.covisible1)
    np.testing.assert_array_equal(fast.samples0, ref.samples0)
    np.testing.assert_array_equal(fast.samples1, ref.samples1)
    np.testing.assert_allclose(fast.score1, ref.score1, atol=1e-9)
    np.testing.assert_array_equal(fast.coords, ref.coords)
    sk = FEATURE_INDEX["sinkhorn"]
    others = [i for i in range(8) if i != sk]
    np.testing.assert_allclose(fast.features[:, others], ref.features[:, others], rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(fast.features[:, sk], ref.features[:, sk], rtol=1e-4, atol=1e-7)  # float32 vs float64


def test_hdl32_sensor_model_is_accepted(street):
    p0, p1, T = street
    assert features(street, n_samples=16).features.shape == (32, 8)
    assert extract_pair_features(p0, p1, T, HDL32E, n_samples=16).features.shape == (32, 8)
