"""Car-like drives: a bounded turning radius, speeds within the recipe's yaw-rate, lateral and longitudinal limits."""

from pathlib import Path

import numpy as np
import pytest

from fact.io.scene import Scan, Scene, odometry_edges
from fact.mapping.evidence import VehicleLimits, kinematic_evidence
from fact.sensors import HDL32E, get_sensor
from fact.sim.drive import STEP_M, DriveLimits, drive_poses, follow_path, speed_profile
from fact.sim.recipe import SPEED_JITTER, get_poses, get_world, load_recipe
from fact.sim.worlds import build_world
from factviz.demo import DEMO_RECIPE

SCENES = Path(__file__).resolve().parents[1] / "scenes"
RECIPES = [*sorted(SCENES.rglob("*.yaml")), DEMO_RECIPE]


def heading(T: np.ndarray) -> np.ndarray:
    return np.unwrap(np.arctan2(T[:, 1, 0], T[:, 0, 0]))


def polyline(*corners, step=STEP_M) -> np.ndarray:
    """Samples ``step`` apart along straight segments through the corners."""
    pts = [np.asarray(corners[0], float)[None]]
    for a, b in zip(corners[:-1], corners[1:]):
        a, b = np.asarray(a, float), np.asarray(b, float)
        n = int(round(np.hypot(*(b - a)) / step))
        pts.append(a + (b - a) * (np.arange(1, n + 1) / n)[:, None])
    return np.concatenate(pts)


def test_a_right_angle_is_cut_to_the_turning_radius_and_left_on_the_new_street():
    ref = polyline((0, 0), (60, 0), (60, 60))
    xy, th, k, progress = follow_path(ref, 6.0)
    assert np.abs(k).max() <= 1 / 6.0 + 1e-12
    assert np.abs(np.diff(th)).max() <= STEP_M / 6.0 + 1e-12  # heading continuous: no kinks
    assert np.abs(np.diff(k)).max() <= STEP_M / 12.0 + 1e-12  # steering at a finite rate
    assert np.all(np.diff(progress) >= 0) and progress[-1] > 0.9 * len(ref)
    np.testing.assert_allclose(th[-1], np.pi / 2, atol=0.01)  # heading north on the new street
    assert np.abs(xy[-40:, 0] - 60.0).max() < 0.1 and np.abs(xy[:100, 1]).max() < 0.01
    cut = np.hypot(*(xy - (60, 0)).T).min()
    assert 1.0 < cut < 6.0  # a real corner is cut (a 6 m arc passes 2.5 m inside it)


def test_a_hairpin_tighter_than_the_car_turns_is_driven_round_at_full_lock():
    ref = polyline((0, 0), (60, 0), (60, 3), (0, 3))  # a U-turn between lanes 3 m apart
    xy, th, k, _ = follow_path(ref, 6.0)
    assert np.abs(k).max() <= 1 / 6.0 + 1e-12
    np.testing.assert_allclose(np.cos(th[-1]), -1.0, atol=0.01)  # and back the other way
    assert np.abs(xy[-20:, 1] - 3.0).max() < 0.3


def test_a_circle_wider_than_the_turning_radius_is_followed():
    a = np.arange(0, 2 * np.pi, STEP_M / 10.0)
    ref = 10.0 * np.stack([np.sin(a), 1 - np.cos(a)], 1)
    xy, _, k, _ = follow_path(ref, 6.0)
    r = np.hypot(xy[:, 0], xy[:, 1] - 10.0)[len(xy) // 4 :]
    assert np.abs(r - 10.0).max() < 1.5 and np.median(np.abs(k[len(k) // 4 :])) == pytest.approx(0.1, rel=0.15)


def test_speed_profile_slows_for_a_curve_within_the_limits():
    lim = DriveLimits(max_yaw_rate=0.6, max_lateral_acc=2.5, max_acc=2.0, max_brake=3.0)
    s = np.arange(0, 400, STEP_M)
    k = np.where((s > 200) & (s < 250), 0.1, 0.0)  # a 10 m radius bend
    v = speed_profile(s, k, np.full_like(s, 15.0), lim)
    assert v[0] == 15.0 and v[-1] == 15.0
    np.testing.assert_allclose(v[(s > 201) & (s < 249)], 5.0)  # lateral limit: sqrt(2.5 x 10) < 0.6 x 10
    dv2 = np.diff(v**2) / (2 * STEP_M)  # longitudinal acceleration
    assert dv2.max() <= 2.0 + 1e-9 and dv2.min() >= -3.0 - 1e-9 and dv2.min() < -2.9


def test_frame_by_frame_poses_are_smooth():
    town = build_world("urban", seed=0, length_m=400)
    T = drive_poses(town, HDL32E, speed_mps=12.0, n_scans=600, every=1, speed_jitter=0.0)
    dt = 1 / HDL32E.rate_hz
    yaw_rate = np.diff(heading(T)) / dt
    v = np.linalg.norm(np.diff(T[:, :2, 3], axis=0), axis=1) / dt
    assert np.abs(yaw_rate).max() > 0.5  # it does turn corners ...
    assert np.abs(yaw_rate).max() < 0.6 * 1.05  # ... at a car's rate,
    assert np.abs(np.diff(yaw_rate)).max() < 0.1  # without kinks (< 2 rad/s^2 at 20 Hz)
    assert np.abs(np.diff(v)).max() < 3.0 * dt * 1.05 and v.min() > 3.5  # slowing within the braking limit


@pytest.mark.parametrize("path", RECIPES, ids=lambda p: str(p.relative_to(p.parents[1])))
def test_every_recipe_drives_within_its_limits(path):
    """The ground-truth drive (first 100 scans) within the driver's limits, and plausible to the product's
    kinematic check with the recipe's vehicle limits."""
    rec = load_recipe(path)
    d = rec.drive
    rec = rec.model_copy(update={"drive": d.model_copy(update={"n_scans": min(d.n_scans, 100)})})
    T = get_poses(rec, get_world(rec))
    sensor = get_sensor(rec.sensor)
    dt = d.scan_every / sensor.rate_hz
    scene = Scene(
        [Scan(np.zeros((1, 3), np.float32))] * len(T), T, odometry_edges(T), sensor, gt_poses=T,
        timestamps=np.arange(len(T)) * dt,
    )  # fmt: skip
    evidence = kinematic_evidence(scene, VehicleLimits.from_dict(rec.vehicle.model_dump()))
    assert not [k for k, e in enumerate(evidence) if e.implausible]
    step = np.linalg.norm(np.diff(T[:, :2, 3], axis=0), axis=1)
    turn = np.abs(np.diff(heading(T)))
    v, yaw_rate = step / dt, turn / dt
    assert v.max() <= d.speed_mps * (1 + SPEED_JITTER) * 1.01
    assert yaw_rate.max() <= d.max_yaw_rate * 1.05
    assert (v * yaw_rate).max() <= d.max_lateral_acc * 1.1
    assert (turn / step).max() <= 1.02 / d.min_turn_radius_m  # curvature bounded
    acc = np.diff(v) / dt  # between consecutive edges' mean speeds
    assert acc.max() <= d.max_acc * 1.1 and -acc.min() <= d.max_brake * 1.1
