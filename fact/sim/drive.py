"""Sensor trajectories: a vehicle driving a world's path, or a given trajectory (KITTI / TUM arrays)."""

from __future__ import annotations

from dataclasses import dataclass, fields

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.spatial.transform import Rotation

from fact.errors import FactError
from fact.geometry import from_quat, from_xyz_rpy
from fact.sensors import SensorModel
from fact.sim.worlds import World

WHEELBASE_M, TRACK_M = 2.7, 1.6
STEP_M = 0.25  # arc-length grid of the path and speed profile
JOINT_SMOOTH_M = 1.0  # the reference is first smoothed by this (sigma): no kinks at its ~1 m sample joints
LOOKAHEAD_M = 5.0  # pure pursuit's lookahead: a driver looks a few car lengths ahead in town
STEER_M = 2.0  # travel from straight to full lock (or back): the steering's rate
SUSPENSION_S, SUSPENSION_DT_S = 0.15, 0.02  # the body's low-pass of the ground (sigma, ~1 Hz), its time grid


@dataclass(frozen=True)
class DriveLimits:
    """How the simulated driver takes the road: a road car driven calmly (m, rad/s, m/s^2).

    A car's turning circle is ~11-12 m kerb to kerb (radius ~6 m at the sensor); in town drivers turn at
    up to ~0.6 rad/s (35 deg/s) and keep the lateral acceleration under ~0.25 g (comfort, not grip), and
    accelerate at ~2 and brake at ~3 m/s^2. At the tightest radius the yaw limit binds: 0.6 x 6 = 3.6 m/s.
    """

    min_turn_radius: float = 6.0
    max_yaw_rate: float = 0.6
    max_lateral_acc: float = 2.5
    max_acc: float = 2.0
    max_brake: float = 3.0

    def __post_init__(self) -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if not np.isfinite(v) or v <= 0:
                raise FactError(f"drive limit {f.name} must be a positive number (got {v!r})")


def _smooth_noise(rng: np.random.Generator, x: np.ndarray, wavelengths: tuple[float, float], n: int = 3) -> np.ndarray:
    """Smooth zero-mean noise of unit-ish amplitude along x: a few random sinusoids."""
    lam = rng.uniform(*wavelengths, n)
    phase = rng.uniform(0, 2 * np.pi, n)
    return np.sin(2 * np.pi * x[:, None] / lam + phase).sum(1) / np.sqrt(n / 2)


def follow_path(
    ref: np.ndarray, min_radius: float, step: float = STEP_M, lookahead_m: float = LOOKAHEAD_M
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """A car steering along a reference path (samples ``step`` apart) by pure pursuit, as a driver does.

    Each ``step`` of travel the car steers towards the reference point ``lookahead_m`` ahead of its own
    progress; its curvature is clipped to 1 / min_radius and changes by at most full lock per STEER_M, so
    it cuts corners that are too tight and rounds every joint, and never turns tighter than min_radius.
    Returns the car's (K,2) positions and headings ``step`` apart, the curvature of the step from each,
    and the index of the reference sample each has reached.
    """
    ref = gaussian_filter1d(np.asarray(ref, np.float64), JOINT_SMOOTH_M / step, axis=0, mode="nearest")
    k_max, dk_max = 1.0 / min_radius, step / (min_radius * STEER_M)
    ahead, window = max(1, int(round(lookahead_m / step))), max(4, int(round(2 * lookahead_m / step)))
    d0 = ref[min(1, len(ref) - 1)] - ref[0]
    p, theta, kappa, j = ref[0].copy(), float(np.arctan2(d0[1], d0[0])), 0.0, 0
    out_p, out_th, out_k, out_j = [], [], [], []
    for _ in range(4 * len(ref)):  # a car that cannot follow (a reference tighter than it can turn) gives up
        near = ref[j : j + window]  # progress: the nearest reference sample a little ahead, never back
        j += int(np.argmin(((near - p) ** 2).sum(1)))
        if j + ahead >= len(ref):
            break
        target = ref[j + ahead] - p
        alpha = np.arctan2(target[1], target[0]) - theta
        want = np.clip(2.0 * np.sin(alpha) / max(np.hypot(*target), step), -k_max, k_max)
        kappa = float(np.clip(want, kappa - dk_max, kappa + dk_max))
        out_p.append(p.copy()), out_th.append(theta), out_k.append(kappa), out_j.append(j)
        mid = theta + 0.5 * kappa * step  # the chord of the arc of this step
        p = p + step * np.array([np.cos(mid), np.sin(mid)])
        theta += kappa * step
    return np.asarray(out_p), np.asarray(out_th), np.asarray(out_k), np.asarray(out_j)


def speed_profile(
    s: np.ndarray, curvature: np.ndarray, cruise: np.ndarray, limits: DriveLimits = DriveLimits()
) -> np.ndarray:
    """Speed (m/s) at arc lengths s: at most cruise, v |k| <= max_yaw_rate, v^2 |k| <= max_lateral_acc,
    reached and left within max_acc (speeding up) and max_brake (slowing down)."""
    k = np.maximum(np.abs(curvature), 1e-9)
    v = np.minimum.reduce([cruise, limits.max_yaw_rate / k, np.sqrt(limits.max_lateral_acc / k)])
    ds = np.diff(s)
    for i in range(1, len(v)):  # speeding up
        v[i] = min(v[i], np.sqrt(v[i - 1] ** 2 + 2 * limits.max_acc * ds[i - 1]))
    for i in range(len(v) - 2, -1, -1):  # braking for what comes
        v[i] = min(v[i], np.sqrt(v[i + 1] ** 2 + 2 * limits.max_brake * ds[i]))
    return v


def _distance_at(t: np.ndarray, time: np.ndarray, s: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Distance driven at times t when the speed changes linearly in time between the samples (time, s, v)."""
    i = np.clip(np.searchsorted(time, t, side="right") - 1, 0, len(time) - 2)
    tau = np.clip(t - time[i], 0.0, time[i + 1] - time[i])
    acc = (v[i + 1] - v[i]) / np.maximum(time[i + 1] - time[i], 1e-12)
    return np.minimum(s[i] + v[i] * tau + 0.5 * acc * tau**2, s[i + 1])


def drive_poses(world: World, sensor: SensorModel, **kw) -> np.ndarray:
    """(N,4,4) T_world_sensor of drive_states (same arguments)."""
    return drive_states(world, sensor, **kw)[0]


def drive_states(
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
    limits: DriveLimits = DriveLimits(),
) -> tuple[np.ndarray, np.ndarray]:
    """(N,4,4) T_world_sensor of a vehicle driving world.path from start_m, one per sensor frame kept, and its
    speed along the path at each (N,), m/s.

    Frames come at sensor.rate_hz; every k-th is kept (n_scans kept frames, or all within duration_s).
    The vehicle wanders a little in its lane and steers along it like a driver (follow_path: never tighter
    than limits.min_turn_radius, cutting corners), slows for curves (limits.max_yaw_rate and
    max_lateral_acc) within max_acc and max_brake, and rides on the ground on its suspension: the sensor
    sits sensor_height above the road and rolls/pitches with its slope, both low-passed (~1 Hz).
    """
    if (n_scans is None) == (duration_s is None):
        raise FactError("give exactly one of n_scans and duration_s")
    if speed_mps <= 0 or every < 1:
        raise FactError(f"speed_mps must be > 0 and every >= 1 (got {speed_mps}, {every})")
    n_frames = (n_scans - 1) * every + 1 if n_scans is not None else int(duration_s * sensor.rate_hz) + 1
    rng = np.random.default_rng([seed, 11])
    s_path = world.path_s
    if start_m > s_path[-1] - LOOKAHEAD_M:
        raise FactError(f"start_m {start_m} is beyond the path end ({s_path[-1]:.0f} m)")
    s0 = np.arange(0.0, s_path[-1], STEP_M)  # the whole path: the car's line does not depend on start_m
    ref = np.stack([np.interp(s0, s_path, world.path[:, i]) for i in range(2)], 1)
    tangent = np.gradient(ref, axis=0)
    tangent /= np.linalg.norm(tangent, axis=1, keepdims=True)
    left = np.stack([-tangent[:, 1], tangent[:, 0]], 1)
    ref = ref + left * (wander_m * _smooth_noise(rng, s0, (40.0, 150.0)))[:, None]
    xy, heading, curvature, progress = follow_path(ref, limits.min_turn_radius)
    first = int(np.searchsorted(progress, int(round(start_m / STEP_M))))  # start_m: along the world's path
    xy, heading, curvature, progress = xy[first:], heading[first:], curvature[first:], progress[first:]
    s = np.arange(len(xy)) * STEP_M
    cruise = speed_mps * (1.0 + speed_jitter * np.clip(_smooth_noise(rng, s0[progress], (100.0, 400.0)), -1, 1))
    v = speed_profile(s, curvature, cruise, limits)
    time = np.concatenate([[0.0], np.cumsum(np.diff(s) / ((v[1:] + v[:-1]) / 2))])
    t_frames = np.arange(n_frames)[::every] / sensor.rate_hz
    if t_frames[-1] > time[-1]:
        need = t_frames[-1] * speed_mps
        raise FactError(
            f"world path too short: {n_frames} frames at {speed_mps} m/s need ~{need:.0f} m after start_m, have {s[-1]:.0f} m"
        )
    # The body on its suspension: the ground's height and slopes under the wheels, low-passed in time
    # (the body follows swells, not bumps), then a little body motion of its own.
    t_fine = np.arange(0.0, t_frames[-1] + SUSPENSION_DT_S, SUSPENSION_DT_S)
    s_fine = _distance_at(t_fine, time, s, v)
    q = np.stack([np.interp(s_fine, s, xy[:, i]) for i in range(2)], 1)
    u = np.stack([np.cos(yaw := np.interp(s_fine, s, heading)), np.sin(yaw)], 1)
    n = np.stack([-u[:, 1], u[:, 0]], 1)
    h = world.ground_height
    ground = np.stack([
        h(q),
        -np.arctan2(h(q + u * WHEELBASE_M / 2) - h(q - u * WHEELBASE_M / 2), WHEELBASE_M),
        np.arctan2(h(q + n * TRACK_M / 2) - h(q - n * TRACK_M / 2), TRACK_M),
    ], 1)  # fmt: skip
    z, pitch, roll = gaussian_filter1d(ground, SUSPENSION_S / SUSPENSION_DT_S, axis=0, mode="nearest").T
    sk = _distance_at(t_frames, time, s, v)
    p = np.stack([np.interp(sk, s, xy[:, i]) for i in range(2)], 1)
    yaw = np.interp(sk, s, heading)
    z, pitch, roll = (np.interp(t_frames, t_fine, x) for x in (z, pitch, roll))
    pitch += 0.003 * _smooth_noise(rng, sk, (15.0, 60.0))
    roll += 0.002 * _smooth_noise(rng, sk, (15.0, 60.0))
    z += sensor_height
    poses = np.stack([from_xyz_rpy(p[k, 0], p[k, 1], z[k], roll[k], pitch[k], yaw[k]) for k in range(len(sk))])
    return poses, np.interp(sk, s, v)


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
