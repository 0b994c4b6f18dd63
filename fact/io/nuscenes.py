"""nuScenes LIDAR_TOP import, read straight from the JSON tables (no nuscenes-devkit needed).

    DATAROOT/VERSION/{scene,sample,sample_data,ego_pose,calibrated_sensor,sensor}.json
    DATAROOT/<sample_data.filename>   .pcd.bin: float32 x, y, z, intensity, ring (20 bytes per point)
    DATAROOT/can_bus/<scene>_pose.json  CAN bus expansion (optional): messages with utime (us), vel (m/s, ego frame)

Quaternions in the tables are (w, x, y, z). Lidar pose = ego_pose @ calibrated_sensor; timestamps are
microseconds in the tables and seconds in the Scene.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from fact.errors import FactError, naming
from fact.geometry import from_quat
from fact.io.assemble import frame_indices, scene_from_files
from fact.io.importers import Option
from fact.io.numbers import unit_quaternion
from fact.io.scene import Odometry, Scene
from fact.io.speeds import interpolate_speeds
from fact.sensors import HDL32E

TABLES = ("scene", "sample", "sample_data", "ego_pose", "calibrated_sensor", "sensor")
CHANNEL = "LIDAR_TOP"


def pose_from_record(rec: dict, path: Path | None = None) -> np.ndarray:
    """4x4 transform of an ego_pose or calibrated_sensor record (translation, rotation w x y z)."""
    t, q = np.asarray(rec["translation"], dtype=np.float64), np.asarray(rec["rotation"], dtype=np.float64)
    if t.shape != (3,) or not np.all(np.isfinite(t)):
        raise FactError(f"record {rec.get('token')!r}: translation must be 3 finite numbers", path)
    return from_quat(t, unit_quaternion(q[[1, 2, 3, 0]] if q.shape == (4,) else q, path))


def _json_list(path: Path, not_a_list: str) -> list:
    try:
        records = json.loads(path.read_bytes())
    except json.JSONDecodeError as exc:
        raise FactError(f"bad JSON: {exc.msg}", path, exc.lineno) from None
    except (UnicodeDecodeError, RecursionError) as exc:
        raise FactError(f"bad JSON: {'nested too deeply' if isinstance(exc, RecursionError) else exc}", path) from None
    if not isinstance(records, list):
        raise FactError(not_a_list, path)
    return records


def load_table(dataroot: Path, version: str, name: str) -> list[dict]:
    """One nuScenes table as a list of records."""
    path = dataroot / version / f"{name}.json"
    if not path.is_file():
        raise FactError(f"nuScenes table {name}.json not found", path)
    return _json_list(path, "a nuScenes table must be a JSON list of records")


def can_bus_speeds(dataroot: Path, scene_name: str, utimes: np.ndarray) -> np.ndarray | None:
    """Speeds over ground hypot(vx, vy) of the CAN bus pose messages at the integer timestamps ``utimes`` (us);
    None without the CAN bus expansion's file for the scene. Times count from the first scan (float precision)."""
    path = dataroot / "can_bus" / f"{scene_name}_pose.json"
    if not path.is_file():
        return None
    msgs = _json_list(path, "a CAN bus message file must be a JSON list of messages")
    if not msgs:
        raise FactError("no CAN bus pose messages", path)
    try:
        t = (np.array([m["utime"] for m in msgs], dtype=np.int64) - utimes[0]) * 1e-6
        vel = np.array([m["vel"] for m in msgs], dtype=np.float64)
    except (KeyError, TypeError, ValueError, OverflowError):
        raise FactError("CAN bus pose messages need utime (us) and vel [vx, vy, vz] (m/s)", path) from None
    if vel.ndim != 2 or vel.shape[1] != 3:
        raise FactError("CAN bus pose messages need vel of 3 values [vx, vy, vz] (m/s)", path)
    return interpolate_speeds(t, np.hypot(vel[:, 0], vel[:, 1]), (utimes - utimes[0]) * 1e-6, path)


def lidar_records(tables: dict[str, list[dict]], scene_name: str, sweeps: bool = True) -> list[dict]:
    """LIDAR_TOP sample_data records of one scene (keyframes, plus sweeps if asked), by timestamp."""
    scenes = {s["name"]: s for s in tables["scene"]}
    if scene_name not in scenes:
        raise FactError(f"no scene {scene_name!r} (found: {', '.join(sorted(map(str, scenes))) or 'none'})")
    token = scenes[scene_name]["token"]
    samples = {s["token"] for s in tables["sample"] if s["scene_token"] == token}
    lidar = {s["token"] for s in tables["sensor"] if s.get("channel") == CHANNEL}
    calib = {c["token"] for c in tables["calibrated_sensor"] if c["sensor_token"] in lidar}
    recs = [
        sd
        for sd in tables["sample_data"]
        if sd["sample_token"] in samples
        and sd["calibrated_sensor_token"] in calib
        and (sweeps or sd.get("is_key_frame", False))
    ]
    return sorted(recs, key=lambda sd: sd["timestamp"])


def import_nuscenes(
    dataroot: str | Path,
    scene_name: str,
    *,
    version: str = "v1.0-mini",
    sweeps: bool = True,
    odometry: Odometry | None = None,
    use_gt_as_estimate: bool = False,
    first: int = 0,
    last: int | None = None,
    step: int = 1,
) -> Scene:
    """Scene of one nuScenes scene's LIDAR_TOP scans with ground-truth poses (ego_pose @ calibrated_sensor).

    Scans first..last (inclusive) by step, in time order. Estimated poses come from
    ``odometry(scans, sensor)``, or are copies of the ground truth when ``use_gt_as_estimate`` is set.
    Speeds over ground come from the CAN bus expansion when DATAROOT/can_bus holds the scene (can_bus_speeds).
    """
    dataroot = Path(dataroot)
    if odometry is None and not use_gt_as_estimate:
        raise FactError("nuScenes import needs odometry for estimated poses (or use_gt_as_estimate)")
    tables = {name: load_table(dataroot, version, name) for name in TABLES}
    with naming(dataroot / version):  # what the tables hold: errors name them
        try:
            recs = lidar_records(tables, scene_name, sweeps)
            if not recs:
                raise FactError(f"scene {scene_name!r} has no {CHANNEL} sample_data", dataroot / version)
            recs = [recs[i] for i in frame_indices(len(recs), first, last, step)]
            ego = {e["token"]: e for e in tables["ego_pose"]}
            cal = {c["token"]: c for c in tables["calibrated_sensor"]}
            sample_data = dataroot / version / "sample_data.json"
            try:
                pairs = [(ego[r["ego_pose_token"]], cal[r["calibrated_sensor_token"]]) for r in recs]
            except KeyError as exc:
                raise FactError(f"sample_data refers to a missing record {exc}", sample_data) from None
            gt = np.stack([pose_from_record(e, dataroot / version) @ pose_from_record(c, dataroot / version)
                           for e, c in pairs])  # fmt: skip
            tokens, files = [str(r["token"]) for r in recs], [dataroot / r["filename"] for r in recs]
            utimes = np.array([r["timestamp"] for r in recs], dtype=np.int64)
        except (KeyError, TypeError, ValueError, AttributeError, OverflowError) as exc:
            raise FactError(f"malformed table records ({type(exc).__name__}: {exc})", dataroot / version) from None
    meta = {"source": "nuscenes", "dataroot": str(dataroot), "version": version, "scene": scene_name, "sweeps": sweeps}
    meta["sample_data_tokens"] = tokens
    if (speeds := can_bus_speeds(dataroot, scene_name, utimes)) is not None:
        meta["speeds"] = "can_bus pose"
    return scene_from_files(
        files,
        HDL32E,
        poses=gt.copy() if odometry is None else None,
        gt_poses=gt,
        timestamps=utimes * 1e-6,
        speeds=speeds,
        odometry=odometry,
        name=f"nuscenes-{scene_name}",
        meta=meta,
    )


# The importer interface (fact.io.importers).
NAME = "nuscenes"
SUMMARY = "nuScenes LIDAR_TOP sweeps of one scene; poses from ego_pose x calibrated_sensor are the ground truth."
SOURCE = "nuScenes data root"
OPTIONS = (
    Option("scene", str, ..., "scene name, e.g. scene-0061"),
    Option("version", str, "v1.0-mini", "table version folder"),
    Option("odometry", str, "icp_p2l", "odometry for the estimate: icp_p2l, gicp, kiss or none (= ground truth)"),
)


def read_scene(source: Path, *, scene: str, odometry: Odometry | None = None, **options) -> Scene:
    """import_nuscenes with the command's option names; no odometry ("none") copies the ground truth."""
    return import_nuscenes(source, scene, odometry=odometry, use_gt_as_estimate=odometry is None, **options)
