"""Trajectory metrics against known answers: ATE with and without alignment, RPE, the rigid alignment."""

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import from_xyz_rpy
from fact.mapping.trajectory import ate, rigid_alignment, rpe


def _gt(n: int = 12) -> np.ndarray:
    """A curving 3-D drive (not collinear, so the alignment is unique)."""
    return np.stack([from_xyz_rpy(2.0 * k, 0.3 * k**1.5, 0.1 * np.sin(k), 0.01 * k, 0.0, 0.15 * k) for k in range(n)])


def _chain(steps: list[np.ndarray]) -> np.ndarray:
    poses = [np.eye(4)]
    for T in steps:
        poses.append(poses[-1] @ T)
    return np.stack(poses)


def test_identical_trajectories_give_zero():
    gt = _gt()
    for align in ("se3", "none"):
        assert all(v == pytest.approx(0.0, abs=1e-12) for v in ate(gt, gt, align).values())
    r = rpe(gt, gt)
    assert r["pairs"] == len(gt) - 1
    assert all(r[k] == pytest.approx(0.0, abs=1e-9) for k in ("trans_rmse_m", "trans_mean_m", "rot_rmse_deg"))


def test_rigidly_moved_trajectory():
    gt = _gt()
    M = from_xyz_rpy(5.0, -3.0, 1.0, 0.2, -0.1, 0.7)
    moved = np.stack([M @ T for T in gt])
    assert ate(moved, gt)["rmse"] == pytest.approx(0.0, abs=1e-9)
    assert rpe(moved, gt)["trans_rmse_m"] == pytest.approx(0.0, abs=1e-9)  # RPE does not see the world frame
    shifted = gt.copy()
    shifted[:, :3, 3] += [3.0, 4.0, 0.0]
    res = ate(shifted, gt, align="none")
    for key in ("rmse", "mean", "median", "max"):
        assert res[key] == pytest.approx(5.0, abs=1e-12)


def test_alignment_recovers_a_known_transform():
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(50, 3)) * 10
    M = from_xyz_rpy(1.5, -2.0, 0.3, 0.4, -0.2, 2.5)  # a large yaw: far from the identity
    moved = pts @ M[:3, :3].T + M[:3, 3]
    np.testing.assert_allclose(rigid_alignment(pts, moved), M, atol=1e-12)
    mirrored = pts * [1, 1, -1]  # the best fit is never a reflection
    assert np.linalg.det(rigid_alignment(pts, mirrored)[:3, :3]) == pytest.approx(1.0)


def test_ate_alignment_does_not_scale():
    gt = _gt()
    big = gt.copy()
    big[:, :3, 3] *= 2.0
    assert ate(big, gt)["rmse"] > 1.0


def test_constant_step_translation_error():
    steps = [from_xyz_rpy(1.0, 0, 0, 0, 0, 0.1) for _ in range(9)]
    gt = _chain(steps)
    est = _chain([T @ from_xyz_rpy(0.1, 0.0, 0.0, 0, 0, 0) for T in steps])  # each step 10 cm too long
    r = rpe(est, gt)
    assert r["trans_rmse_m"] == pytest.approx(0.1, abs=1e-12) and r["trans_mean_m"] == pytest.approx(0.1, abs=1e-12)
    assert r["rot_rmse_deg"] == pytest.approx(0.0, abs=1e-9)
    straight = [from_xyz_rpy(1.0, 0, 0, 0, 0, 0) for _ in range(9)]
    r3 = rpe(_chain([T @ from_xyz_rpy(0.1, 0, 0, 0, 0, 0) for T in straight]), _chain(straight), delta=3)
    assert r3["pairs"] == 7 and r3["trans_mean_m"] == pytest.approx(0.3, abs=1e-12)  # errors add up along a line


def test_single_rotation_error_at_one_step():
    steps = [from_xyz_rpy(1.0, 0.2, 0, 0, 0, 0.05) for _ in range(10)]
    bad = list(steps)
    bad[4] = bad[4] @ from_xyz_rpy(0, 0, 0, 0, 0, np.radians(3.0))  # 3 degrees of yaw, no translation
    r = rpe(_chain(bad), _chain(steps))
    assert r["rot_mean_deg"] == pytest.approx(3.0 / 10, abs=1e-9)
    assert r["rot_rmse_deg"] == pytest.approx(3.0 / np.sqrt(10), abs=1e-9)
    assert r["trans_rmse_m"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize(
    "est, gt, match",
    [
        (np.stack([np.eye(4)] * 3), np.stack([np.eye(4)] * 4), "3 estimated poses for 4"),
        (np.eye(4)[None], np.eye(4)[None], "at least 2 poses"),
        (np.zeros((3, 3, 4)), np.zeros((3, 3, 4)), "must be \\(N,4,4\\)"),
    ],
)
def test_bad_input_is_a_fact_error(est, gt, match):
    with pytest.raises(FactError, match=match):
        ate(est, gt)
    with pytest.raises(FactError, match=match):
        rpe(est, gt)


def test_bad_options():
    gt = _gt(4)
    with pytest.raises(FactError, match="alignment"):
        ate(gt, gt, align="sim3")
    with pytest.raises(FactError, match="delta"):
        rpe(gt, gt, delta=4)
