"""The simulated lidar: beam elevations, range noise, range limits, drops, frames, determinism, speed."""

import time
from dataclasses import replace

import numpy as np
import pytest
import trimesh

from fact.geometry import from_xyz_rpy, transform_points
from fact.sensors import HDL32E, HDL64E
from fact.sim.drive import drive_poses
from fact.sim.lidar import Lidar, LidarEffects, RayScene, simulate_scan
from fact.sim.worlds import build_world

IDEAL = LidarEffects.ideal()


def box(extents, centre) -> trimesh.Trimesh:
    return trimesh.creation.box(extents=extents, transform=trimesh.transformations.translation_matrix(centre))


def room(half: float) -> trimesh.Trimesh:
    """Inside of a closed cube: every ray hits a wall."""
    return box((2 * half,) * 3, (0, 0, 0))


def wall(x: float) -> trimesh.Trimesh:
    """A large wall whose face is the plane x = const, facing -x."""
    return box((1.0, 200.0, 200.0), (x + 0.5, 0, 0))


def ranges(scan):
    return np.linalg.norm(scan.points.astype(np.float64), axis=1)


def elevation(scan):
    p = scan.points.astype(np.float64)
    return np.arctan2(p[:, 2], np.hypot(p[:, 0], p[:, 1]))


@pytest.mark.parametrize("sensor", [HDL32E, HDL64E])
def test_points_lie_on_the_sensor_beams(sensor):
    effects = LidarEffects()  # default: noise, drops and per-beam calibration jitter
    scan = Lidar(room(30.0), sensor, effects=effects).scan(np.eye(4), np.random.default_rng(0))
    el = elevation(scan)
    nearest = np.abs(el[:, None] - sensor.elevations()[None]).min(1)
    assert nearest.max() < 6 * effects.elevation_jitter_rad < sensor.vertical_resolution_rad / 4
    beams = np.unique(np.abs(el[:, None] - sensor.elevations()[None]).argmin(1))
    assert len(beams) == sensor.beams


def test_ideal_scan_has_every_ray_on_exact_beams_and_azimuths():
    s = HDL32E
    scan = Lidar(room(30.0), s, effects=IDEAL).scan(np.eye(4), np.random.default_rng(0))
    assert len(scan.points) == s.beams * s.azimuth_steps
    assert np.abs(elevation(scan)[: s.beams] - s.elevations()).max() < 1e-5
    az = np.arctan2(scan.points[:: s.beams, 1], scan.points[:: s.beams, 0]) % (2 * np.pi)
    np.testing.assert_allclose(np.diff(az[:10]), 2 * np.pi / s.azimuth_steps, atol=1e-5)


def test_range_noise_matches_the_sensor_model():
    """Flat wall 10 m ahead: residual range std ~ range_noise_m with noise on, ~0 with it off."""

    def residuals(effects):
        scan = Lidar(wall(10.0), HDL32E, effects=effects).scan(np.eye(4), np.random.default_rng(1))
        r = ranges(scan)
        return r - 10.0 * r / scan.points[:, 0].astype(np.float64)  # measured minus true range along the ray

    noisy = residuals(replace(IDEAL, range_noise=True))
    assert len(noisy) > 5000
    assert abs(noisy.std() - HDL32E.range_noise_m) < 0.1 * HDL32E.range_noise_m
    assert abs(noisy.mean()) < 1e-3
    assert np.abs(residuals(IDEAL)).max() < 1e-4


def test_min_and_max_range_are_respected():
    s = HDL32E
    near_box = box((0.4, 0.4, 3.0), (1.0, 0, 0))
    mesh = trimesh.util.concatenate([room(s.max_range_m * 1.5), near_box])
    scan = Lidar(mesh, s).scan(np.eye(4), np.random.default_rng(0))
    r = ranges(scan)
    assert len(r) == 0 or (r.min() >= s.min_range_m and r.max() <= s.max_range_m)
    scan = Lidar(room(40.0), s, effects=IDEAL).scan(np.eye(4), np.random.default_rng(0))
    assert ranges(scan).max() <= s.max_range_m and len(scan.points) > 0


def test_drops_thin_out_returns():
    s = HDL32E
    full = s.beams * s.azimuth_steps
    scan = Lidar(room(20.0), s).scan(np.eye(4), np.random.default_rng(0))
    kept = len(scan.points) / full
    print(f"default effects keep {kept:.1%} of rays in a 40 m room")
    assert 0.75 < kept < 0.95
    no_random = Lidar(room(20.0), s, effects=replace(LidarEffects(), random_drop=0.0))
    assert len(no_random.scan(np.eye(4), np.random.default_rng(0)).points) > len(scan.points)


def test_grazing_returns_are_dropped_more():
    """On a floor seen at 1.8 m height, far (grazing) rings keep fewer returns than near ones."""
    floor = box((400.0, 400.0, 1.0), (0, 0, -2.3))
    s = HDL64E
    pts = Lidar(floor, s, effects=replace(IDEAL, grazing_max=0.8)).scan(np.eye(4), np.random.default_rng(0)).points
    el = np.arctan2(pts[:, 2], np.hypot(pts[:, 0], pts[:, 1]))
    beam = np.abs(el[:, None] - s.elevations()[None]).argmin(1)
    counts = np.bincount(beam, minlength=s.beams)
    assert counts[0] > 0.95 * s.azimuth_steps  # steepest beam, ~5 m away
    reach = 1.8 / np.tan(-s.elevations().clip(max=-1e-6))
    far = np.flatnonzero((reach > 40) & (reach < s.max_range_m))  # grazing beyond 88 deg
    assert len(far) >= 2 and counts[far].max() < 0.6 * s.azimuth_steps


def test_points_are_in_the_sensor_frame_far_from_the_origin():
    """Sensor at x=5000 turned 90 deg facing a wall: points mapped to the world lie on the wall to < 1 mm."""
    mesh = box((200.0, 1.0, 200.0), (5000, 4020.5, 0))
    T = from_xyz_rpy(5000.0, 4000.0, 1.8, 0.0, 0.0, np.pi / 2)
    scan = Lidar(mesh, HDL32E, effects=IDEAL).scan(T, np.random.default_rng(0))
    assert scan.points.dtype == np.float32 and scan.intensity.dtype == np.float32
    world = transform_points(T, scan.points.astype(np.float64))
    assert np.abs(world[:, 1] - 4020.0).max() < 1e-3
    assert (scan.points[:, 0] > 0).all()  # the wall is ahead of the sensor (+x)


def test_scans_are_deterministic_for_a_seed_and_vary_with_it():
    lidar = Lidar(room(25.0), HDL32E)
    a = lidar.scan(np.eye(4), np.random.default_rng(5))
    b = Lidar(room(25.0), HDL32E).scan(np.eye(4), np.random.default_rng(5))
    c = lidar.scan(np.eye(4), np.random.default_rng(6))
    np.testing.assert_array_equal(a.points, b.points)
    np.testing.assert_array_equal(a.intensity, b.intensity)
    assert len(a.points) != len(c.points) or not np.array_equal(a.points, c.points)
    assert a.intensity.min() >= 0 and a.intensity.max() <= 1


def test_simulate_scan_and_a_shared_scene():
    scene = RayScene(room(25.0))
    a = simulate_scan(scene, HDL32E, np.eye(4), np.random.default_rng(0), effects=IDEAL)
    b = Lidar(scene, HDL64E, effects=IDEAL).scan(np.eye(4), np.random.default_rng(0))
    assert len(a.points) == HDL32E.beams * HDL32E.azimuth_steps
    assert len(b.points) == HDL64E.beams * HDL64E.azimuth_steps


def test_scan_timing_in_a_world():
    """Not a tight assert: prints time per scan for both sensors (one thread)."""
    world = build_world("mixed", seed=0, length_m=300)
    for sensor in (HDL32E, HDL64E):
        lidar = Lidar(world, sensor, nthreads=1)
        poses = drive_poses(world, sensor, speed_mps=10, n_scans=6, every=int(sensor.rate_hz))
        rng = np.random.default_rng(0)
        t = time.perf_counter()
        n = [len(lidar.scan(T, rng).points) for T in poses]
        dt = (time.perf_counter() - t) / len(poses)
        print(f"{sensor.name}: {dt * 1e3:.1f} ms per scan, {np.mean(n):.0f} points ({world.n_triangles} triangles)")
        assert dt < 2.0 and min(n) > 0.3 * sensor.beams * sensor.azimuth_steps


def test_range_noise_and_beam_bias_overrides():
    """A set sigma replaces the sensor's; a per-beam bias shifts each beam's ranges by one fixed offset."""

    def residuals(effects, seed=1):
        lidar = Lidar(wall(10.0), HDL32E, effects=effects)
        scan = lidar.scan(np.eye(4), np.random.default_rng(seed))
        r = ranges(scan)
        beam = np.abs(elevation(scan)[:, None] - lidar.elevations[None]).argmin(1)
        return r - 10.0 * r / scan.points[:, 0].astype(np.float64), beam, lidar

    noisy, _, _ = residuals(replace(IDEAL, range_noise=True, range_noise_m=0.04))
    assert abs(noisy.std() - 0.04) < 0.004
    biased, beam, lidar = residuals(replace(IDEAL, beam_range_bias_m=0.02))
    assert np.abs(lidar.beam_bias).max() > 0.01
    for b in np.unique(beam):  # without noise every return of a beam sits at its bias
        np.testing.assert_allclose(biased[beam == b], lidar.beam_bias[b], atol=1e-4)
    again, _, lidar2 = residuals(replace(IDEAL, beam_range_bias_m=0.02), seed=2)
    np.testing.assert_array_equal(lidar.beam_bias, lidar2.beam_bias)  # fixed per sensor, not per scan


def test_an_ouster_os1_128_scan_has_its_128_beams():
    from fact.sensors import OS1_128
    from fact.sim.recipe import Recipe, get_lidar, get_world

    rec = Recipe.model_validate(
        {
            "name": "os",
            "sensor": "os128",
            "world": {"style": "urban", "seed": 2, "length_m": 120},
            "drive": {"n_scans": 2},
        }
    )
    world = get_world(rec)
    x, y = world.path[5]
    T = np.eye(4)
    T[:3, 3] = (x, y, 1.8 + world.terrain.height(np.array([[x, y]]))[0])
    pts = get_lidar(rec, world).scan(T, np.random.default_rng(0)).points.astype(np.float64)
    el = np.degrees(np.arcsin(pts[:, 2] / np.linalg.norm(pts, axis=1)))
    # 128 beams 0.337 deg apart from -21.82 to +20.95 deg; range noise is along the ray, so each ring keeps
    # its elevation up to the per-beam calibration jitter (0.02 deg).
    assert -21.9 < el.min() < -21.7 and el.max() < 21.0
    rings = np.unique(np.round((el - np.degrees(OS1_128.elevation_min_rad)) / 0.3368))
    assert 100 < len(rings) <= 128  # most beams see something (the upper ones hit facades)
