"""The classical baselines against constructed cases with known answers."""

import numpy as np
import pytest

from fact.baselines.coral import CoralClassifier, CoralSettings, coral_features
from fact.geometry import from_xyz_rpy
from fact.sensors import HDL32E


def surfaces(seed: int, n: int = 40000) -> np.ndarray:
    """A street as a sensor sees it: ground, two facades and a pole, sampled anew for every scan (1 cm noise)."""
    rng = np.random.default_rng(seed)
    k = n // 4
    ground = np.c_[rng.uniform(-10, 10, (k, 2)), np.full(k, -1.8)]
    wall_x = np.c_[np.full(k, 8.0), rng.uniform(-10, 10, k), rng.uniform(-1.8, 4, k)]
    wall_y = np.c_[rng.uniform(-10, 8, k), np.full(k, -6.0), rng.uniform(-1.8, 4, k)]
    a = rng.uniform(0, 2 * np.pi, k)
    pole = np.c_[3 + 0.2 * np.cos(a), 4 + 0.2 * np.sin(a), rng.uniform(-1.8, 4, k)]
    return np.vstack([ground, wall_x, wall_y, pole]) + rng.normal(scale=0.01, size=(4 * k, 3))


def test_coral_gain_is_about_zero_for_two_scans_of_one_scene_and_grows_with_the_offset():
    target, source = surfaces(0), surfaces(1)
    gains = [coral_features(target, source, from_xyz_rpy(d, 0.5 * d, 0, 0, 0, 0), HDL32E).gain
             for d in (0.0, 0.05, 0.2, 0.5)]  # fmt: skip
    assert abs(gains[0]) < 0.15
    assert all(b > a for a, b in zip(gains, gains[1:])), gains
    assert gains[-1] > 1.0


def test_coral_of_a_cloud_with_itself_counts_every_overlapping_point():
    pts = surfaces(2)
    f = coral_features(pts, pts, np.eye(4), HDL32E, CoralSettings(reject_share=0.0, min_points=1))
    assert f.enough_overlap and f.overlap_share == 1.0
    assert f.gain == pytest.approx(0.0, abs=0.2)  # the joint neighbourhood holds each point twice


def test_coral_reports_too_little_overlap():
    f = coral_features(surfaces(3), surfaces(4), from_xyz_rpy(200.0, 0, 0, 0, 0, 0), HDL32E)  # 200 m apart
    assert not f.enough_overlap and f.overlap_share < 0.05


def test_binary_and_ordinal_classifiers_recover_separable_classes():
    rng = np.random.default_rng(5)
    y = np.repeat(np.arange(3), 40)
    X = np.c_[y * 1.0 + rng.normal(scale=0.1, size=len(y)), rng.normal(size=len(y))]  # H_joint carries the class
    binary = CoralClassifier(2).fit(X, (y > 0).astype(int))
    assert (binary.predict(X) == (y > 0)).mean() > 0.97
    ordinal = CoralClassifier(3).fit(X, y)
    assert (ordinal.predict(X) == y).mean() > 0.95
    p = ordinal.p_at_least(X)
    assert p.shape == (len(y), 2) and (np.diff(p, axis=1) <= 0).all()


def test_residuals_are_zero_at_the_truth_and_the_plane_residual_sees_only_the_normal_offset():
    from fact.baselines.residuals import residuals

    rng = np.random.default_rng(6)
    plane = np.c_[rng.uniform(-10, 10, (20000, 2)), np.zeros(20000)]
    same = residuals(plane, plane, np.eye(4), voxel=0)
    assert same.fitness == 1.0 and same.point_rmse == pytest.approx(0, abs=1e-9)
    assert same.plane_rmse == pytest.approx(0, abs=1e-9) and same.gicp_rmse == pytest.approx(0, abs=1e-6)
    lifted = residuals(plane, plane, from_xyz_rpy(0, 0, 0.05, 0, 0, 0), voxel=0)  # 5 cm along the normal
    assert lifted.plane_rmse == pytest.approx(0.05, rel=1e-3) and lifted.point_rmse == pytest.approx(0.05, rel=1e-2)
    slid = residuals(plane, plane, from_xyz_rpy(0.05, 0, 0, 0, 0, 0), voxel=0)  # 5 cm within the plane
    assert slid.plane_rmse < 1e-6 and 0.01 < slid.point_rmse < 0.05  # a slide the plane cannot show
    far = residuals(plane, plane, from_xyz_rpy(0, 0, 5.0, 0, 0, 0), voxel=0)
    assert far.fitness == 0.0 and far.n_inliers == 0


def test_cloud_distances_of_a_cloud_and_its_translate():
    from fact.baselines.cloud_metrics import cloud_distances

    rng = np.random.default_rng(7)
    grid = np.stack(np.meshgrid(*[np.arange(0.0, 10.0, 2.0)] * 3), -1).reshape(-1, 3)  # spacing >> the shift
    t = np.array([0.3, -0.2, 0.1])
    d = cloud_distances(grid, grid, from_xyz_rpy(*t, 0, 0, 0), sinkhorn_points=len(grid))
    assert d.chamfer_m == pytest.approx(np.linalg.norm(t)) and d.hausdorff_m == pytest.approx(np.linalg.norm(t))
    assert d.sinkhorn == pytest.approx(0.5 * t @ t, rel=1e-3)
    same = cloud_distances(grid, grid + rng.normal(scale=1e-9, size=grid.shape), np.eye(4))
    assert same.chamfer_m < 1e-8 and abs(same.sinkhorn) < 1e-6


def test_every_baseline_is_cross_validated_into_the_classes():
    from fact.baselines.measures import SCORES, baseline_predictions

    rng = np.random.default_rng(8)
    true = np.repeat(np.arange(5), 12)
    rows = []
    for y in true:  # every measure grows with the class, one row per pair
        row = {name: float(y) + rng.normal(scale=0.05) for name in SCORES}
        row.update(coral_h_joint=float(y) + rng.normal(scale=0.05), coral_h_sep=rng.normal(scale=0.05))
        rows.append(row)
    rows[0]["point_rmse"] = np.inf  # no inlier: counted as the worst
    preds = baseline_predictions(rows, true, 5)
    assert set(preds) == {"coral", *SCORES}
    for name, pred in preds.items():
        assert (pred == true).mean() > 0.9, name
