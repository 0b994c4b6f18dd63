"""Import a plain folder of scans plus a poses file; also the scene-assembly helpers shared by all importers."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from fact.errors import FactError
from fact.formats.kitti_poses import read_kitti_poses
from fact.formats.pointcloud import LazyScans
from fact.formats.tum import read_tum
from fact.scene import Odometry, Scene, odometry_edges
from fact.sensors import SensorModel, get_sensor

SCAN_SUFFIXES = (".ply", ".pcd", ".bin")


def natural_key(name: str) -> list:
    """Sort key that orders 'scan2' before 'scan10'."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


def frame_indices(n: int, first: int = 0, last: int | None = None, step: int = 1) -> range:
    """Indices first, first+step, ... up to ``last`` (inclusive; None = the end) of n frames."""
    if step < 1 or first < 0 or (last is not None and last < first):
        raise FactError(f"bad frame selection first={first} last={last} step={step}")
    sel = range(first, n if last is None else min(last + 1, n), step)
    if len(sel) < 2:
        raise FactError(f"frame selection first={first} last={last} step={step} keeps {len(sel)} of {n} scans (need 2)")
    return sel


def scene_from_files(
    files: Sequence[Path],
    sensor: SensorModel,
    *,
    poses: np.ndarray | None = None,
    gt_poses: np.ndarray | None = None,
    timestamps: np.ndarray | None = None,
    odometry: Odometry | None = None,
    name: str = "scene",
    meta: dict | None = None,
) -> Scene:
    """A Scene of lazily read scans; estimated poses given, or from ``odometry``; consecutive odometry edges."""
    scans = LazyScans(files)
    if poses is None:
        if odometry is None:
            raise FactError("no estimated poses: give a poses file or run odometry")
        poses, edges = odometry(scans, sensor)
    else:
        edges = odometry_edges(poses)
    scene = Scene(scans, poses, edges, sensor, gt_poses, name, timestamps, meta or {})
    scene.validate()
    return scene


def check_count(n: int, n_scans: int, path: str | Path, what: str = "poses") -> None:
    """Refuse a poses (or times) file whose entry count differs from the scan count."""
    if n != n_scans:
        raise FactError(f"{n} {what} for {n_scans} scans", path)


def import_folder(
    scans_dir: str | Path,
    poses_path: str | Path,
    pose_format: Literal["kitti", "tum"] = "kitti",
    sensor: str = "hdl32",
) -> Scene:
    """Scene from a folder of .ply/.pcd/.bin scans (natural name order) and a KITTI or TUM poses file."""
    scans_dir = Path(scans_dir)
    if not scans_dir.is_dir():
        raise FactError("scan folder not found", scans_dir)
    files = sorted(
        (f for f in scans_dir.iterdir() if f.is_file() and f.suffix.lower() in SCAN_SUFFIXES),
        key=lambda f: natural_key(f.name),
    )
    if not files:
        raise FactError(f"no scans ({', '.join(SCAN_SUFFIXES)}) in folder", scans_dir)
    timestamps = None
    if pose_format == "kitti":
        poses = read_kitti_poses(poses_path)
    elif pose_format == "tum":
        timestamps, poses = read_tum(poses_path)
    else:
        raise FactError(f"unknown pose format {pose_format!r} (expected kitti or tum)")
    check_count(len(poses), len(files), poses_path)
    meta = {"source": "folder", "scans_dir": str(scans_dir), "poses": str(poses_path), "files": [f.name for f in files]}
    return scene_from_files(
        files, get_sensor(sensor), poses=poses, timestamps=timestamps, name=scans_dir.name, meta=meta
    )
