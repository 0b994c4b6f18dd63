"""Import a plain folder of scans plus a poses file (KITTI or TUM) and optionally the pose graph (g2o)."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from fact.errors import FactError
from fact.io.assemble import check_count, graph_edges, natural_key, scene_from_files
from fact.io.deskewing import Deskew, as_deskew
from fact.io.importers import Option
from fact.io.kitti_poses import read_kitti_poses
from fact.io.scene import Scene
from fact.io.speeds import read_speeds
from fact.io.tum import read_tum
from fact.sensors import get_sensor

SCAN_SUFFIXES = (".ply", ".pcd", ".bin")


def scan_files(folder: Path) -> list[Path]:
    """The folder's .ply/.pcd/.bin scans in natural name order; FactError when it holds none."""
    files = sorted((f for f in Path(folder).iterdir() if f.is_file() and f.suffix.lower() in SCAN_SUFFIXES),
                   key=lambda f: natural_key(f.name))  # fmt: skip
    if not files:
        raise FactError(f"no scans ({', '.join(SCAN_SUFFIXES)}) in folder", folder)
    return files


def import_folder(
    scans_dir: str | Path,
    poses_path: str | Path,
    pose_format: Literal["kitti", "tum"] = "kitti",
    sensor: str = "hdl32",
    graph_path: str | Path | None = None,
    speeds_path: str | Path | None = None,
    deskew: Deskew | None = None,
) -> Scene:
    """Scene from a folder of .ply/.pcd/.bin scans (natural name order) and a KITTI or TUM poses file;
    the pose graph's edges from a g2o file when given (see graph_edges), else consecutive odometry edges;
    speeds over ground from a speeds file or KITTI oxts folder when given (fact.io.speeds). Per-point times
    (PCD/PLY time fields) are relative to the TUM timestamps when given; ``deskew`` (fact.io.deskewing) deskews
    the scans that have them by the poses, at the TUM timestamps or index / sensor rate."""
    deskew = as_deskew(deskew)
    scans_dir = Path(scans_dir)
    if not scans_dir.is_dir():
        raise FactError("scan folder not found", scans_dir)
    files = scan_files(scans_dir)
    timestamps = None
    if pose_format == "kitti":
        poses = read_kitti_poses(poses_path)
    elif pose_format == "tum":
        timestamps, poses = read_tum(poses_path)
    else:
        raise FactError(f"unknown pose format {pose_format!r} (expected kitti or tum)")
    check_count(len(poses), len(files), poses_path)
    meta = {"source": "folder", "scans_dir": str(scans_dir), "poses": str(poses_path), "files": [f.name for f in files]}
    edges = None
    if graph_path is not None:
        edges, meta["graph"] = graph_edges(graph_path, len(files)), str(graph_path)
    speeds = None
    if speeds_path is not None:
        speeds, meta["speeds"] = read_speeds(speeds_path, len(files), timestamps), str(speeds_path)
    return scene_from_files(
        files,
        get_sensor(sensor),
        poses=poses,
        timestamps=timestamps,
        speeds=speeds,
        edges=edges,
        name=scans_dir.name,
        meta=meta,
        deskew=deskew,
    )


# The importer interface (fact.io.importers).
NAME = "folder"
SUMMARY = "A folder of .ply/.pcd/.bin scans (sorted by name) plus a KITTI or TUM trajectory, optionally the pose graph."
SOURCE = "folder of .ply/.pcd/.bin scans (sorted by name)"
OPTIONS = (
    Option("poses", Path, ..., "trajectory file, one pose per scan (T_world_lidar)"),
    Option("pose_format", str, "kitti", "kitti or tum"),
    Option("sensor", str, "hdl32", "sensor preset (`fact sensor list`) or sensor file SENSOR.yaml"),
    Option("graph", Path | None, None, "pose graph (g2o, lidar frame) whose edges to score; default consecutive"),
    Option("speeds", Path | None, None, "speeds file (one per scan, or time speed rows) or KITTI oxts folder"),
    Option("deskew", bool, False, "deskew scans by their per-point times (PCD/PLY time field) and the poses"),
)


def read_scene(source: Path, *, poses: Path, graph: Path | None = None, speeds: Path | None = None, odometry=None,
               **options) -> Scene:  # fmt: skip
    """import_folder with the command's option names (the poses are given: no odometry; ``deskew``: the
    deskewing function or None, fact.io.importers.Option)."""
    return import_folder(source, poses, graph_path=graph, speeds_path=speeds, **options)
