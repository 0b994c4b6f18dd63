"""Sensor trajectories: a vehicle driving a world's path, or a given trajectory (KITTI / TUM arrays)."""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from fact.errors import FactError
from fact.geometry import from_quat, from_xyz_rpy
from fact.sensors import SensorModel
from fact.sim.worlds import World

WHEELBASE_M, TRACK_M = 2.7, 1.6
STEP_M = 0.25  # arc-length grid of the speed profile


def _smooth_noise(rng: np.random.Generator, x: np.ndarray, wavelengths: tuple[float, float], n: int = 3) -> np.ndarray:
    """Smooth zero-mean noise of unit-ish amplitude along x: a few random sinusoids."""
    lam = rng.uniform(*wavelengths, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    return np.sin(2 * np.pi * x[:, None] / lam + phase).sum(1) / np.sqrt(n / 2)


def drive_poses(
    world: World,
    sensor: SensorModel,
    *,
    speed_mps: float = 10.0,
    n_scans: int | None = None,
    duration_s: float | None = None,
    every: int = 1,
    start_m: float = 0.0,
    seed: int = 0,
    sensor_height: float = 1.8,
    wander_m: float = 0.3,
    speed_jitter: float = 0.05,
    max_lateral_acc: float = 2.5,
    max_acc: float = 2.0,
) -> np.ndarray:
    """(N,4,4) T_world_sensor of a vehicle driving world.path from start_m, one per sensor frame kept.

    Frames come at sensor.rate_hz; every k-th is kept (n_scans kept frames, or all within duration_s).
    The vehicle slows for curves (lateral acceleration limit), wanders a little in its lane, sits on the
    ground (z = ground + sensor_height) and rolls/pitches with the ground slope.
    """
    if (n_scans is None) == (duration_s is None):
        raise FactError("give exactly one of n_scans and duration_s")
    if speed_mps <= 0 or every < 1:
        raise FactError(f"speed_mps must be > 0 and every >= 1 (got {speed_mps}, {every})")
    n_frames = (n_scans - 1) * every + 1 if n_scans is not None else int(duration_s * sensor.rate_hz) + 1
    rng = np.random.default_rng([seed, 11])
    seg = np.linalg.norm(np.diff(world.path, axis=0), axis=1)
    s_path = np.concatenate([[0.0], np.cumsum(seg)])
    s = np.arange(start_m, s_path[-1], STEP_M)
    if len(s) < 2:
        raise FactError(f"start_m {start_m} is beyond the path end ({s_path[-1]:.0f} m)")
    xy = np.stack([np.interp(s, s_path, world.path[:, i]) for i in range(2)], 1)
    tangent = np.gradient(xy, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    left = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
    xy = xy + left * (wander_m * _smooth_noise(rng, s, (40.0, 150.0)))[:, None]

    heading = np.unwrap(np.arctan2(*np.gradient(xy, axis=0).T[::-1]))
    curvature = np.abs(gaussian_filter1d(np.gradient(heading, STEP_M), 4.0 / STEP_M))
    v = speed_mps * (1.0 + speed_jitter * np.clip(_smooth_noise(rng, s, (100.0, 400.0)), -1, 1))
    v = np.minimum(v, np.sqrt(max_lateral_acc / np.maximum(curvature, 1e-9)))
    for order in (slice(None), slice(None, None, -1)):  # acceleration, then braking limit
        vv = v[order]
        for i in range(1, len(vv)):
            vv[i] = min(vv[i], np.sqrt(vv[i - 1] ** 2 + 2 * max_acc * STEP_M))
        v[order] = vv
    time = np.concatenate([[0.0], np.cumsum(STEP_M / ((v[1:] + v[:-1]) / 2))])
    t_frames = np.arange(n_frames)[::every] / sensor.rate_hz
    if t_frames[-1] > time[-1]:
        need = t_frames[-1] * speed_mps
        raise FactError(
            f"world path too short: {n_frames} frames at {speed_mps} m/s need ~{need:.0f} m after start_m, have {s[-1] - s[0]:.0f} m"
        )
    sk = np.interp(t_frames, time, s)
    p = np.stack([np.interp(sk, s, xy[:, i]) for i in range(2)], 1)
    yaw = np.interp(sk, s, heading)
    u = np.stack([np.cos(yaw), np.sin(yaw)], 1)
    n = np.stack([-u[:, 1], u[:, 0]], 1)
    h = world.ground_height
    pitch = -np.arctan2(h(p + u * WHEELBASE_M / 2) - h(p - u * WHEELBASE_M / 2), WHEELBASE_M)
    roll = np.arctan2(h(p + n * TRACK_M / 2) - h(p - n * TRACK_M / 2), TRACK_M)
    # Suspension: a little body motion on top of the ground slope.
    pitch += 0.003 * _smooth_noise(rng, sk, (15.0, 60.0))
    roll += 0.002 * _smooth_noise(rng, sk, (15.0, 60.0))
    z = h(p) + sensor_height
    return np.stack([from_xyz_rpy(p[k, 0], p[k, 1], z[k], roll[k], pitch[k], yaw[k]) for k in range(len(sk))])


def poses_from_trajectory(
    trajectory: np.ndarray, *, world: World | None = None, sensor_height: float = 1.8
) -> np.ndarray:
    """(N,4,4) poses from a trajectory array: (N,4,4), (N,3,4) or KITTI rows (N,12), or TUM rows (N,7|8:
    [t] x y z qx qy qz qw). Rotations are re-orthonormalised; with a world, z is put on its ground.

    The poses must be T_world_sensor with z up (KITTI camera poses need the camera-to-lidar extrinsic first).
    """
    a = np.asarray(trajectory, dtype=np.float64)
    if a.ndim == 3 and a.shape[1:] in ((4, 4), (3, 4)):
        T = np.tile(np.eye(4), (len(a), 1, 1))
        T[:, :3, :] = a[:, :3, :]
    elif a.ndim == 2 and a.shape[1] == 12:
        T = np.tile(np.eye(4), (len(a), 1, 1))
        T[:, :3, :] = a.reshape(-1, 3, 4)
    elif a.ndim == 2 and a.shape[1] in (7, 8):
        rows = a[:, -7:]
        T = np.stack([from_quat(r[:3], r[3:] / np.linalg.norm(r[3:])) for r in rows])
    else:
        raise FactError(f"trajectory of shape {a.shape} is none of (N,4,4), (N,3,4), (N,12), (N,7), (N,8)")
    if not np.isfinite(T).all():
        raise FactError("trajectory has non-finite values")
    T[:, :3, :3] = Rotation.from_matrix(T[:, :3, :3]).as_matrix()
    if world is not None:
        T[:, 2, 3] = world.ground_height(T[:, :2, 3]) + sensor_height
    return T
