"""Drives along a world's path, given trajectories, and scene recipes (load, validate, build)."""

from pathlib import Path

import numpy as np
import pytest

from fact.errors import FactError
from fact.geometry import to_quat
from fact.sensors import HDL32E, HDL64E
from fact.sim.drive import drive_poses, poses_from_trajectory
from fact.sim.recipe import get_lidar, get_poses, get_world, load_recipe, scan_rng
from fact.sim.worlds import build_world
from factviz.demo import DEMO_RECIPE

SCENES = Path(__file__).resolve().parents[1] / "scenes"


@pytest.fixture(scope="module")
def corridor():
    return build_world("corridor", seed=0, length_m=300, corridor_length_m=250)


@pytest.fixture(scope="module")
def town():
    return build_world("urban", seed=0, length_m=400)


def assert_rigid(T):
    R = T[:, :3, :3]
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    np.testing.assert_array_equal(T[:, 3], np.broadcast_to([0, 0, 0, 1.0], (len(T), 4)))


@pytest.mark.parametrize("sensor, every", [(HDL32E, 1), (HDL32E, 4), (HDL64E, 3)])
def test_spacing_matches_speed_over_rate(corridor, sensor, every):
    T = drive_poses(corridor, sensor, speed_mps=10.0, n_scans=30, every=every, start_m=30.0, speed_jitter=0.0)
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert len(T) == 30
    np.testing.assert_allclose(np.median(step), 10.0 * every / sensor.rate_hz, rtol=0.02)


def test_poses_are_rigid_heading_along_the_path_on_the_ground(town):
    T = drive_poses(town, HDL32E, speed_mps=8.0, n_scans=120, every=4, sensor_height=1.73)
    assert T.shape == (120, 4, 4) and T.dtype == np.float64
    assert_rigid(T)
    motion = np.diff(T[:, :2, 3], axis=0)
    forward = T[:-1, :2, 0]
    cos = (motion * forward).sum(1) / np.linalg.norm(motion, axis=1) / np.linalg.norm(forward, axis=1)
    assert np.median(cos) > 0.99 and cos.min() > 0.8
    # On its suspension: the body follows the ground's swells, not every bump.
    np.testing.assert_allclose(T[:, 2, 3] - town.ground_height(T[:, :2, 3]), 1.73, atol=0.03)
    tilt = np.degrees(np.arccos(T[:, 2, 2]))
    assert 0.01 < tilt.max() < 3.0  # some roll/pitch, never much
    lateral = np.min(np.linalg.norm(T[:, None, :2, 3] - town.path[None], axis=2), axis=1)
    assert np.median(lateral) < 0.5 and lateral.max() < 2.0  # wanders a little in the lane, cuts corners
    assert town.network.clearance(T[:, :2, 3]).max() < -0.5  # and stays on the road


def test_drive_slows_for_corners(town):
    T = drive_poses(town, HDL32E, speed_mps=12.0, n_scans=200, every=2, speed_jitter=0.0)
    step = np.linalg.norm(np.diff(T[:, :3, 3], axis=0), axis=1)
    assert step.max() == pytest.approx(12.0 * 2 / HDL32E.rate_hz, rel=0.02)
    assert step.min() < 0.6 * step.max()


def test_drive_is_deterministic_and_seeded(town):
    a = drive_poses(town, HDL32E, n_scans=20, seed=1)
    b = drive_poses(town, HDL32E, n_scans=20, seed=1)
    c = drive_poses(town, HDL32E, n_scans=20, seed=2)
    np.testing.assert_array_equal(a, b)
    assert not np.allclose(a, c)


def test_drive_errors(town):
    with pytest.raises(FactError, match="too short"):
        drive_poses(town, HDL32E, speed_mps=10.0, n_scans=500, every=10)
    with pytest.raises(FactError, match="exactly one"):
        drive_poses(town, HDL32E)
    assert len(drive_poses(town, HDL32E, duration_s=1.0)) == 21


def test_poses_from_trajectory_formats(town):
    T = drive_poses(town, HDL64E, n_scans=10, every=5)
    kitti = T[:, :3, :].reshape(-1, 12)
    tum = np.array([[k * 0.1, *to_quat(P)[0], *to_quat(P)[1]] for k, P in enumerate(T)])
    for a in (T, T[:, :3, :], kitti, tum, tum[:, 1:]):
        np.testing.assert_allclose(poses_from_trajectory(a), T, atol=1e-9)
    lifted = T.copy()
    lifted[:, 2, 3] += 5.0
    on_ground = T.copy()
    on_ground[:, 2, 3] = town.ground_height(T[:, :2, 3]) + 1.8
    np.testing.assert_allclose(poses_from_trajectory(lifted, world=town, sensor_height=1.8), on_ground, atol=1e-9)
    with pytest.raises(FactError, match="shape"):
        poses_from_trajectory(np.zeros((4, 5)))


def test_shipped_recipes_load():
    names = {p.stem for p in SCENES.glob("*.yaml")}
    assert {"tiny", "urban", "suburban", "highway", "carpark", "corridor"} <= names
    for path in SCENES.glob("*.yaml"):
        r = load_recipe(path)
        assert r.name == path.stem
    demo = load_recipe(DEMO_RECIPE)
    assert demo.name == "demo"
    assert demo.world.style == "mixed" and demo.sensor == "hdl32" and demo.drive.n_scans >= 150


def test_tiny_recipe_builds_world_poses_and_scans():
    r = load_recipe(SCENES / "tiny.yaml")
    world = get_world(r)
    poses = get_poses(r, world)
    lidar = get_lidar(r, world)
    rng = scan_rng(r)
    assert poses.shape == (r.drive.n_scans, 4, 4)
    scan = lidar.scan(poses[0], rng)
    assert len(scan.points) > 10_000


@pytest.mark.parametrize(
    "text, match",
    [
        ("name: x\nworld: {style: urban\n", "unreadable YAML"),
        ("- just\n- a list\n", "must be a YAML mapping"),
        ("world: {style: urban}\n", "invalid recipe: drive"),
        ("world: {style: moon}\ndrive: {n_scans: 5}\n", "invalid recipe: world.style"),
        ("world: {style: urban, params: {towers: 1}}\ndrive: {n_scans: 5}\n", "unknown urban world parameter 'towers'"),
        ("world: {style: urban}\ndrive: {n_scans: 5, speed: 3}\n", "invalid recipe: drive.speed"),
        ("world: {style: urban}\ndrive: {n_scans: 1}\n", "drive.n_scans"),
        ("world: {style: urban, length_m: 50}\ndrive: {n_scans: 100}\n", "drive needs ~"),
        ("world: {style: urban}\ndrive: {n_scans: 5}\nsensor: velodyne\n", "invalid recipe: sensor"),
        ("world: {style: urban}\ndrive: {n_scans: 5}\nlidar: {random_drop: lots}\n", "lidar.random_drop"),
        ("world: {style: urban}\ndrive: {n_scans: 5}\nregistration: {method: ndt}\n", "registration.method"),
        ("world: {style: urban}\ndrive: {n_scans: 5}\nregistration: {oracle_loops: true}\n", "oracle_loops"),
        ("world: {style: urban}\ndrive: {n_scans: 5, min_turn_radius_m: 1}\n", "drive.min_turn_radius_m"),
        ("world: {style: urban}\ndrive: {n_scans: 5}\nvehicle: {max_jerk: 3}\n", "vehicle.max_jerk"),
        ("world: {style: urban}\ndrive: {n_scans: 5}\nvehicle: {max_yaw_rate: 0.5}\n", "max_yaw_rate 0.6 is above"),
        ("world: {style: urban}\ndrive: {n_scans: 5, speed_mps: 30}\nvehicle: {max_speed: 25}\n", "vehicle's limit 25"),
    ],
)
def test_bad_recipes_give_one_line_fact_errors(tmp_path, text, match):
    path = tmp_path / "bad.yaml"
    path.write_text(text)
    with pytest.raises(FactError, match=match) as info:
        load_recipe(path)
    assert "\n" not in str(info.value) and str(path) in str(info.value)


def test_the_recipe_gives_the_driver_and_the_car_their_limits(tmp_path):
    from fact.mapping.evidence import VehicleLimits
    from fact.sim.drive import DriveLimits

    default = load_recipe(SCENES / "tiny.yaml")
    assert default.drive.limits() == DriveLimits() and default.vehicle.limits() == VehicleLimits()
    (tmp_path / "r.yaml").write_text(
        "world: {style: urban}\ndrive: {n_scans: 5, max_yaw_rate: 0.4, min_turn_radius_m: 8}\n"
        "vehicle: {max_yaw_rate: 1.0, max_lateral_acceleration: 6}\n"
    )
    rec = load_recipe(tmp_path / "r.yaml")
    assert rec.drive.limits() == DriveLimits(min_turn_radius=8.0, max_yaw_rate=0.4)
    assert rec.vehicle.limits() == VehicleLimits(max_yaw_rate=1.0, max_lateral_acceleration=6.0)
    assert VehicleLimits.from_dict(rec.vehicle.model_dump(mode="json")) == rec.vehicle.limits()


def test_missing_recipe(tmp_path):
    with pytest.raises(FactError, match="recipe not found"):
        load_recipe(tmp_path / "nope.yaml")


def test_recipe_with_a_trajectory_file(tmp_path):
    from fact.geometry import from_xyz_rpy
    from fact.io.kitti_poses import write_kitti_poses
    from fact.sim.recipe import get_poses, get_world, load_recipe

    traj = np.stack([from_xyz_rpy(20.0 + 2 * i, 0.0, 0.0, 0, 0, 0.01 * i) for i in range(5)])
    write_kitti_poses(tmp_path / "traj.txt", traj)
    (tmp_path / "r.yaml").write_text(
        "name: t\nsensor: hdl32\nworld: {style: urban, seed: 0, length_m: 150}\n"
        "drive: {n_scans: 4, trajectory: traj.txt}\n"
    )
    rec = load_recipe(tmp_path / "r.yaml")
    world = get_world(rec)
    poses = get_poses(rec, world)
    assert poses.shape == (4, 4, 4)
    np.testing.assert_allclose(poses[:, :2, 3], traj[:4, :2, 3])
    np.testing.assert_allclose(poses[:, 2, 3], world.ground_height(traj[:4, :2, 3]) + 1.8)
    # The scene cache is keyed by the trajectory's content too: an edited trajectory is a new scene.
    from fact.sim.cache import recipe_digest

    before = recipe_digest(tmp_path / "r.yaml")
    write_kitti_poses(tmp_path / "traj.txt", traj)  # rewritten, same content
    assert recipe_digest(tmp_path / "r.yaml") == before  # same content, same key
    write_kitti_poses(tmp_path / "traj.txt", np.stack([from_xyz_rpy(21.0 + 2 * i, 0, 0, 0, 0, 0) for i in range(5)]))
    assert recipe_digest(tmp_path / "r.yaml") != before
