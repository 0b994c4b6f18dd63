"""Import a plain folder of scans plus a poses file; also the scene-assembly helpers shared by all importers."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path
from typing import Literal

import numpy as np

from fact.errors import FactError
from fact.formats.g2o import read_g2o
from fact.formats.kitti_poses import read_kitti_poses
from fact.formats.pointcloud import LazyScans
from fact.formats.tum import read_tum
from fact.scene import Edge, Odometry, Scene, odometry_edges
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


def graph_edges(path: str | Path, n_all: int, sel: Sequence[int] | None = None) -> list[Edge]:
    """The edges of a user's g2o pose graph (measured T_i_j and information, lidar frame) over the scans.

    The vertex ids must be consecutive integers (from 0, 1 or any start), one per scan: the k-th id is
    scan k. With ``sel`` (the scans kept of n_all) the graph may cover all scans, and then the edges
    between kept scans are re-indexed into the selection and the others dropped, or just the kept ones.
    An edge between neighbouring scans is odometry, any other a loop closure.
    """
    graph = read_g2o(path)
    ids = sorted(graph.vertices)
    if len(ids) == n_all:
        kept = range(n_all) if sel is None else sel
    elif sel is not None and len(ids) == len(sel):
        kept = range(len(sel))
    else:
        selected = "" if sel is None else f" ({len(sel)} selected)"
        raise FactError(f"{len(ids)} graph vertices for {n_all} scans{selected}", path)
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise FactError("graph vertex ids are not consecutive integers", path)
    index = {k: i for i, k in enumerate(kept)}  # graph position -> scene scan
    edges, seen = [], set()
    for a, b, T, info in graph.edges:
        if a not in graph.vertices or b not in graph.vertices:
            raise FactError(f"graph edge {a}-{b} names a vertex that is not in the file", path)
        if a == b:
            raise FactError(f"graph edge {a}-{b} joins a vertex to itself", path)
        i, j = index.get(a - ids[0]), index.get(b - ids[0])
        if i is None or j is None:
            continue
        if (pair := frozenset((i, j))) in seen:
            raise FactError(f"the graph has more than one edge between scans {min(i, j)} and {max(i, j)}", path)
        seen.add(pair)
        edges.append(Edge(i, j, T, "odometry" if abs(i - j) == 1 else "loop", info))
    if not edges:
        raise FactError("no graph edges between the scans kept", path)
    return edges


def scene_from_files(
    files: Sequence[Path],
    sensor: SensorModel,
    *,
    poses: np.ndarray | None = None,
    gt_poses: np.ndarray | None = None,
    timestamps: np.ndarray | None = None,
    odometry: Odometry | None = None,
    edges: list[Edge] | None = None,
    name: str = "scene",
    meta: dict | None = None,
) -> Scene:
    """A Scene of lazily read scans; estimated poses given, or from ``odometry``; the edges given (a user's
    pose graph), else consecutive odometry edges."""
    scans = LazyScans(files)
    if poses is None:
        if odometry is None:
            raise FactError("no estimated poses: give a poses file or run odometry")
        poses, odo_edges = odometry(scans, sensor)
        edges = odo_edges if edges is None else edges
    elif edges is None:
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
    graph_path: str | Path | None = None,
) -> Scene:
    """Scene from a folder of .ply/.pcd/.bin scans (natural name order) and a KITTI or TUM poses file;
    the pose graph's edges from a g2o file when given (see graph_edges), else consecutive odometry edges."""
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
    edges = None
    if graph_path is not None:
        edges, meta["graph"] = graph_edges(graph_path, len(files)), str(graph_path)
    return scene_from_files(
        files, get_sensor(sensor), poses=poses, timestamps=timestamps, edges=edges, name=scans_dir.name, meta=meta
    )
