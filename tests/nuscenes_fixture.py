"""A tiny table set in the nuScenes layout, with hand-built expected LIDAR_TOP poses."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fact.io.pointbin import write_nuscenes_bin


def rot_z(a: float) -> tuple[list[float], np.ndarray]:
    """Quaternion (w, x, y, z) and matrix of a rotation by a about z, written out by hand."""
    c, s = np.cos(a), np.sin(a)
    return [np.cos(a / 2), 0.0, 0.0, np.sin(a / 2)], np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])


def rot_x(a: float) -> tuple[list[float], np.ndarray]:
    """Quaternion (w, x, y, z) and matrix of a rotation by a about x."""
    c, s = np.cos(a), np.sin(a)
    return [np.cos(a / 2), np.sin(a / 2), 0.0, 0.0], np.array([[1, 0, 0], [0, c, -s], [0, s, c]])


def _T(R: np.ndarray, t) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = R, t
    return T


def write_nuscenes_tables(dataroot: Path, version: str = "v1.0-mini", seed: int = 0, can_bus: bool = False) -> dict:
    """Write scene-0001 (2 keyframes + 1 sweep of LIDAR_TOP, one CAM_FRONT record) and scene-0002.

    Returns the scene name and, for its LIDAR_TOP records in time order: token, timestamp (us),
    is_key_frame, the expected pose ego @ calib, the points and intensities written, and the filename.
    With ``can_bus``, also scene-0001's CAN bus pose messages (50 Hz, vel = (3, -4, 0.7) * (1 + dt)) and each
    lidar record's expected speed 5 * (1 + dt), dt seconds since the first message.
    """
    rng = np.random.default_rng(seed)
    q_cal, R_cal = rot_x(0.3)
    t_cal = [0.9, -0.05, 1.8]
    sensors = [{"token": "s-lidar", "channel": "LIDAR_TOP", "modality": "lidar"},
               {"token": "s-cam", "channel": "CAM_FRONT", "modality": "camera"}]  # fmt: skip
    calib = [
        {"token": "c-lidar", "sensor_token": "s-lidar", "translation": t_cal, "rotation": q_cal, "camera_intrinsic": []},
        {"token": "c-cam", "sensor_token": "s-cam", "translation": [1, 0, 1.5], "rotation": [1, 0, 0, 0], "camera_intrinsic": []},
    ]  # fmt: skip
    scenes = [
        {"token": "sc1", "name": "scene-0001", "first_sample_token": "sa1", "last_sample_token": "sa2", "nbr_samples": 2},
        {"token": "sc2", "name": "scene-0002", "first_sample_token": "sa3", "last_sample_token": "sa3", "nbr_samples": 1},
    ]  # fmt: skip
    samples = [
        {"token": "sa1", "scene_token": "sc1", "timestamp": 1_532_402_927_647_951, "prev": "", "next": "sa2"},
        {"token": "sa2", "scene_token": "sc1", "timestamp": 1_532_402_928_147_847, "prev": "sa1", "next": ""},
        {"token": "sa3", "scene_token": "sc2", "timestamp": 1_532_402_990_000_000, "prev": "", "next": ""},
    ]
    # (token, sample, timestamp, key frame, calibrated sensor, ego yaw, ego translation)
    plan = [
        ("sd1", "sa1", 1_532_402_927_647_951, True, "c-lidar", 0.4, [600.5, 1640.25, 0.1]),
        ("sd2", "sa2", 1_532_402_927_897_000, False, "c-lidar", 0.7, [602.0, 1641.5, 0.2]),
        ("sd3", "sa2", 1_532_402_928_147_847, True, "c-lidar", 1.2, [603.5, 1643.0, 0.15]),
        ("sd4", "sa1", 1_532_402_927_650_000, True, "c-cam", 0.4, [600.5, 1640.25, 0.1]),
        ("sd5", "sa3", 1_532_402_990_000_000, True, "c-lidar", -2.0, [10.0, 20.0, 0.0]),
    ]
    sample_data, ego_poses, expected = [], [], []
    for token, sample, ts, key, cal, yaw, t_ego in plan:
        folder = "samples" if key else "sweeps"
        channel = "LIDAR_TOP" if cal == "c-lidar" else "CAM_FRONT"
        filename = f"{folder}/{channel}/n008__{channel}__{ts}.{'pcd.bin' if channel == 'LIDAR_TOP' else 'jpg'}"
        (dataroot / folder / channel).mkdir(parents=True, exist_ok=True)
        q_ego, R_ego = rot_z(yaw)
        ego_poses.append({"token": f"e-{token}", "timestamp": ts, "rotation": q_ego, "translation": t_ego})
        sample_data.append({
            "token": token, "sample_token": sample, "ego_pose_token": f"e-{token}", "calibrated_sensor_token": cal,
            "timestamp": ts, "fileformat": "pcd" if channel == "LIDAR_TOP" else "jpg", "is_key_frame": key,
            "height": 0, "width": 0, "filename": filename, "prev": "", "next": "",
        })  # fmt: skip
        if channel == "LIDAR_TOP":
            pts = rng.uniform(-40, 40, (300, 3)).astype(np.float32)
            inten = rng.uniform(0, 100, 300).astype(np.float32)
            write_nuscenes_bin(dataroot / filename, pts, inten, rng.integers(0, 32, 300))
            if sample != "sa3":
                pose = _T(R_ego, t_ego) @ _T(R_cal, t_cal)
                expected.append(
                    {
                        "token": token,
                        "timestamp": ts,
                        "key": key,
                        "pose": pose,
                        "points": pts,
                        "intensity": inten,
                        "filename": filename,
                    }
                )
        else:
            (dataroot / filename).write_bytes(b"\xff\xd8")
    sample_data = [sample_data[k] for k in (4, 2, 0, 3, 1)]  # tables are not in time order
    tables = {"scene": scenes, "sample": samples, "sample_data": sample_data, "ego_pose": ego_poses,
              "calibrated_sensor": calib, "sensor": sensors}  # fmt: skip
    (dataroot / version).mkdir(parents=True, exist_ok=True)
    for name, records in tables.items():
        (dataroot / version / f"{name}.json").write_text(json.dumps(records, indent=1))
    if can_bus:
        t0 = 1_532_402_927_600_000
        msgs = [{"utime": t0 + 20_000 * k, "pos": [0, 0, 0], "orientation": [1, 0, 0, 0], "accel": [0, 0, 0],
                 "rotation_rate": [0, 0, 0], "vel": [3 * (1 + 0.02 * k), -4 * (1 + 0.02 * k), 0.7 * (1 + 0.02 * k)]}
                for k in range(31)]  # fmt: skip
        (dataroot / "can_bus").mkdir(exist_ok=True)
        (dataroot / "can_bus" / "scene-0001_pose.json").write_text(json.dumps(msgs))
        for e in expected:
            e["speed"] = 5 * (1 + (e["timestamp"] - t0) * 1e-6)
    return {"scene": "scene-0001", "lidar": expected}
