"""Ego-motion within a sweep: firing poses, the simulator's raw sweep and deskewing it, on hand-computed cases."""

from dataclasses import replace

import numpy as np
import pytest
import trimesh

from fact.errors import FactError
from fact.geometry import from_xyz_rpy, se3_exp
from fact.mapping.deskew import deskew, firing_poses, sweep_twist
from fact.sensors import HDL32E as _HDL32E
from fact.sim.lidar import Lidar, LidarEffects

HDL32E = replace(_HDL32E, rate_hz=10.0)  # the HDL-32E at 10 Hz: 100 ms sweeps


def wall(x=10.0):
    """A vertical wall facing the sensor at x, 40 m wide and 20 m high."""
    box = trimesh.creation.box(extents=(0.2, 40.0, 20.0))
    box.apply_translation((x + 0.1, 0.0, 0.0))
    return box


def test_firing_poses_are_the_screw_motion_of_the_twist():
    xi = np.array([0.01, -0.02, 0.3, 9.0, 0.5, -0.1])
    tau = np.array([-0.05, -1e-9, 0.0, 0.02, 0.05])
    R, t = firing_poses(xi, tau)
    for k, s in enumerate(tau):
        T = se3_exp(xi * s)
        assert np.allclose(R[k], T[:3, :3], atol=1e-12) and np.allclose(t[k], T[:3, 3], atol=1e-12)
    with pytest.raises(FactError, match="6 finite"):
        firing_poses(np.zeros(5), tau)


def test_the_firing_times_run_clockwise_from_the_back_through_the_front():
    lidar = Lidar(wall(), HDL32E, effects=LidarEffects.ideal())
    tau = lidar.firing_times()
    az = 2 * np.pi * np.arange(HDL32E.azimuth_steps) / HDL32E.azimuth_steps
    period = 1 / HDL32E.rate_hz
    assert tau[0] == 0.0  # facing forward: the reference time
    assert np.all(np.abs(tau) <= period / 2 + 1e-12)
    left = (az > 0.1) & (az < np.pi - 0.1)  # the left side (+y) comes before the front, the right after
    assert np.all(tau[left] < 0) and np.all(tau[(az > np.pi + 0.1) & (az < 2 * np.pi - 0.1)] > 0)


def test_a_wall_scanned_while_driving_at_it_is_skewed_by_the_distance_driven_and_deskewing_undoes_it():
    v = 10.0  # m/s towards the wall at x = 10 m, HDL-32E at 10 Hz
    lidar = Lidar(wall(), HDL32E, effects=LidarEffects.ideal())
    twist = np.array([0, 0, 0, v, 0, 0.0])
    scan = lidar.scan(np.eye(4), np.random.default_rng(0), twist)
    on = np.abs(scan.points[:, 0] - 10) < 1.0  # the wall's points (the rest is empty space)
    p, tau = scan.points[on].astype(np.float64), scan.times[on].astype(np.float64)
    az = np.arctan2(p[:, 1], p[:, 0])
    # by hand: fired at tau = -az / (2 pi 10 Hz) from x = v tau, a ray meets the wall 10 - v tau ahead
    assert np.allclose(tau, -az / (2 * np.pi * 10.0), atol=1e-6)
    assert np.allclose(p[:, 0], 10.0 - v * tau, atol=1e-4)
    assert p[:, 0].max() - p[:, 0].min() > 0.3  # ~ +-45 deg of wall: +-12.5 ms, +-0.125 m
    assert np.allclose(deskew(p, tau, twist)[:, 0], 10.0, atol=1e-4)
    still = lidar.scan(np.eye(4), np.random.default_rng(0))
    assert still.times is None and np.allclose(still.points[np.abs(still.points[:, 0] - 10) < 1, 0], 10.0, atol=1e-4)


def test_a_turning_sweep_is_deskewed_into_the_reference_frame():
    twist = np.array([0, 0, 0.8, 6.0, 0, 0.0])  # a 0.8 rad/s turn at 6 m/s
    T = from_xyz_rpy(-2.0, 1.0, 0.0, 0.0, 0.0, 0.1)
    lidar = Lidar(wall(), HDL32E, effects=LidarEffects.ideal())
    scan = lidar.scan(T, np.random.default_rng(1), twist)
    world = deskew(scan.points, scan.times, twist).astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    on = np.abs(world[:, 0] - 10) < 1.0
    assert on.sum() > 1000 and np.allclose(world[on, 0], 10.0, atol=2e-4)  # the wall, straight again


def test_sweep_twist_from_a_trajectory_at_constant_velocity():
    xi = np.array([0.0, 0.01, 0.4, 12.0, 0.2, 0.0])
    times = np.array([0.0, 0.1, 0.25, 0.3])
    poses = np.stack([from_xyz_rpy(1, 2, 0, 0, 0, 0.3) @ se3_exp(xi * t) for t in times])
    for i in range(4):
        assert np.allclose(sweep_twist(poses, times, i), xi, atol=1e-9)
    assert np.array_equal(sweep_twist(poses[:1], times[:1], 0), np.zeros(6))
    with pytest.raises(FactError, match="increase"):
        sweep_twist(poses, np.zeros(4), 1)


def test_a_simulated_drive_with_raw_sweeps_is_deskewed_by_its_odometry():
    from pathlib import Path

    from fact.mapping.register import register_scene
    from fact.sim.recipe import load_recipe
    from fact.sim.simulate import simulate_scans

    rec = load_recipe(Path(__file__).resolve().parent.parent / "scenes" / "tiny.yaml")
    rec = rec.model_copy(update={"lidar": {**rec.lidar, "sweep_motion": True}})
    raw = simulate_scans(rec, progress=False)
    assert all(s.times is not None and len(s.times) == len(s.points) for s in raw.scans)
    span = max(float(np.ptp(s.times)) for s in raw.scans)
    assert span == pytest.approx(1 / raw.sensor.rate_hz, rel=0.01)  # one revolution
    kept = list(raw.scans)
    scene = register_scene(raw, method="gicp", loops=False, deskew=True, progress=False)
    assert all(s.times is None for s in scene.scans)  # handed on deskewed, as a mapping pipeline does
    # deskewed by the estimated motion: within a few mm of deskewing by the true one
    for k in (0, 3, len(kept) - 1):
        true = deskew(kept[k].points, kept[k].times, sweep_twist(scene.gt_poses, scene.timestamps, k))
        assert np.abs(scene.scans[k].points - true).max() < 0.02
    assert max(scene.true_epsilon(e) for e in scene.edges) < 0.05


@pytest.mark.parametrize("deskewed", [True, False])
def test_an_errors_drive_with_raw_sweeps_is_deskewed_by_its_odometry_unless_the_recipe_keeps_them_raw(deskewed):
    from pathlib import Path

    from fact.sim.recipe import load_recipe
    from fact.sim.simulate import simulate_scans, simulate_scene

    rec = load_recipe(Path(__file__).resolve().parent.parent / "scenes" / "tiny.yaml")
    rec = rec.model_copy(update={"lidar": {**rec.lidar, "sweep_motion": True},
                                 "registration": rec.registration.model_copy(update={"method": "perturbed",
                                                                                     "deskew": deskewed})})  # fmt: skip
    raw = simulate_scans(rec, progress=False).scans
    scene = simulate_scene(rec, progress=False)
    assert len(scene.edges) and all(e.kind in ("odometry", "loop") for e in scene.edges)
    for k in (1, len(raw) - 1):
        true = deskew(raw[k].points, raw[k].times, sweep_twist(scene.gt_poses, scene.timestamps, k))
        if deskewed:  # by the estimated motion: within a few mm of the true motion's
            assert scene.scans[k].times is None and np.abs(scene.scans[k].points - true).max() < 0.02
        else:
            assert np.array_equal(scene.scans[k].points, raw[k].points)
