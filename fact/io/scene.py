"""The scene model (scans, poses, pose graph, sensor) and its native folder.

Native scene folder (round-trips exactly)::

    SCENE/
      scene.yaml      name, format version, sensor model, scan count, flags, loop edges, timestamps, speeds
      scans/000000.bin ...  float32 x, y, z, intensity per point, in the scan's own sensor frame
      poses.txt       estimated poses T_world_sensor, KITTI 3x4 text
      poses_gt.txt    ground-truth poses, same form (optional)
      graph.g2o       the pose graph: VERTEX_SE3:QUAT (estimated poses), EDGE_SE3:QUAT (T_i_j, information)
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from functools import lru_cache
from pathlib import Path
from typing import Literal

import numpy as np
import yaml

from fact.errors import FactError, naming
from fact.geometry import epsilon, relative
from fact.io.g2o import G2OGraph, read_g2o, write_g2o
from fact.io.kitti_poses import read_kitti_poses, write_kitti_poses
from fact.io.pointbin import check_points, read_bin, write_bin
from fact.sensors import SensorModel
from fact.yamlfile import read_mapping

FORMAT_VERSION = "fact-scene/1"
EdgeKind = Literal["odometry", "loop"]


@dataclass
class Scan:
    """One lidar scan in its own sensor frame."""

    points: np.ndarray  # (N,3) float32
    intensity: np.ndarray | None = None  # (N,) float32
    times: np.ndarray | None = None  # (N,) float32 s, each point's firing time from the scan's (fact.mapping.deskew)


@dataclass
class Edge:
    """A pose-graph edge: T_i_j maps the source scan j into the target scan i's frame."""

    target: int
    source: int
    T: np.ndarray
    kind: EdgeKind = "odometry"
    information: np.ndarray = field(default_factory=lambda: np.eye(6))  # rotation-first

    @property
    def key(self) -> tuple[int, int]:
        return (self.target, self.source)


# Odometry for importers: scans and sensor -> (estimated poses, odometry edges with their information).
Odometry = Callable[[Sequence[Scan], SensorModel], "tuple[np.ndarray, list[Edge]]"]


@dataclass
class Scene:
    """Ordered scans, estimated poses, optional ground truth, the pose graph and the sensor model."""

    scans: Sequence[Scan]
    poses: np.ndarray  # (N,4,4) T_world_sensor, estimated
    edges: list[Edge]
    sensor: SensorModel
    gt_poses: np.ndarray | None = None
    name: str = "scene"
    timestamps: np.ndarray | None = None
    meta: dict = field(default_factory=dict)
    # (N,) the sensor's speed over ground at each scan (m/s) from a source beside the lidar: wheel odometry,
    # the CAN bus, a GNSS/INS velocity. It makes a slide along a corridor observable (fact.mapping.evidence).
    speeds: np.ndarray | None = None
    constraints: dict = field(default_factory=dict, init=False, repr=False, compare=False)  # fact.mapping.degeneracy

    def __len__(self) -> int:
        return len(self.scans)

    def validate(self) -> None:
        """Check sizes and edge indices; raises FactError."""
        n = len(self.scans)
        if self.poses.shape != (n, 4, 4):
            raise FactError(f"{len(self.poses)} poses for {n} scans")
        if self.gt_poses is not None and self.gt_poses.shape != (n, 4, 4):
            raise FactError(f"{len(self.gt_poses)} ground-truth poses for {n} scans")
        if self.timestamps is not None and len(self.timestamps) != n:
            raise FactError(f"{len(self.timestamps)} timestamps for {n} scans")
        if self.speeds is not None:
            check_speeds(self.speeds, n)
        for e in self.edges:
            if not (0 <= e.target < n and 0 <= e.source < n) or e.target == e.source:
                raise FactError(f"edge ({e.target}, {e.source}) does not join two scans of {n}")

    def gt_relative(self, edge: Edge) -> np.ndarray:
        """Ground-truth T_i_j of an edge (needs ground truth)."""
        if self.gt_poses is None:
            raise FactError("scene has no ground-truth poses")
        return relative(self.gt_poses[edge.target], self.gt_poses[edge.source])

    def true_epsilon(self, edge: Edge, T_est: np.ndarray | None = None) -> float:
        """Point transformation error of an edge's estimate (default its T) over the source scan's points."""
        return epsilon(self.scans[edge.source].points, self.gt_relative(edge), edge.T if T_est is None else T_est)


TimeSource = Literal["timestamps", "rate"]


def scan_clock(timestamps: np.ndarray | None, sensor: SensorModel, n: int) -> tuple[np.ndarray, TimeSource] | None:
    """The times (s) of n scans: their timestamps, else index / sensor.rate_hz; None when neither is known."""
    if timestamps is not None:
        return np.asarray(timestamps, np.float64), "timestamps"
    rate = float(getattr(sensor, "rate_hz", 0.0) or 0.0)
    return (np.arange(n) / rate, "rate") if np.isfinite(rate) and rate > 0 else None


def check_speeds(speeds: np.ndarray, n: int) -> None:
    """Raise FactError unless ``speeds`` are n finite, non-negative m/s values."""
    v = np.asarray(speeds)
    if v.shape != (n,):
        raise FactError(f"{len(v.reshape(-1))} speeds for {n} scans")
    if (bad := np.flatnonzero(~np.isfinite(v) | (v < 0))).size:
        raise FactError(f"speeds must be finite and >= 0 m/s (scan {int(bad[0])}: {v[bad[0]]})")


def odometry_edges(poses: np.ndarray) -> list[Edge]:
    """Edges (i, i+1) between consecutive scans, with T taken from the poses."""
    return [Edge(i, i + 1, relative(poses[i], poses[i + 1]), "odometry") for i in range(len(poses) - 1)]


class ScanFiles(Sequence):
    """Scans read from files on access by ``reader(path) -> Scan``, with a small cache."""

    def __init__(self, files: Sequence[str | Path], reader: Callable[[Path], Scan], cache: int = 64):
        self.files = [Path(f) for f in files]
        self._get = lru_cache(maxsize=cache)(lambda i: reader(self.files[i]))

    def __len__(self) -> int:
        return len(self.files)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        if i < 0:
            i += len(self)
        if not 0 <= i < len(self):
            raise IndexError(i)
        return self._get(i)


def folder_scans(files: list[Path], has_intensity: bool) -> ScanFiles:
    """The .bin scans of a scene folder (intensity dropped when the scene has none)."""

    def read(path: Path) -> Scan:
        pts, inten = read_bin(path)
        return Scan(pts, inten if has_intensity else None)

    return ScanFiles(files, read)


def _umask() -> int:
    """The process's umask, read without changing it where Linux shows it (os.umask alone would, for a moment)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("Umask:"):
                return int(line.split()[1], 8)
    except OSError:
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextmanager
def atomic_dir(out: str | Path) -> Iterator[Path]:
    """Yield a temporary sibling folder that replaces ``out`` only if the block succeeds."""
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{out.name}.", dir=out.parent))
    tmp.chmod(0o777 & ~_umask())  # mkdtemp's 0700 would outlive the rename: the mode a plain mkdir gives
    try:
        yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    if out.exists():
        old = out.with_name(f".{out.name}.old")
        shutil.rmtree(old, ignore_errors=True)
        os.replace(out, old)
        os.replace(tmp, out)
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, out)


def _write_contents(scene: Scene, root: Path) -> None:
    (root / "scans").mkdir()
    has_intensity = any(s.intensity is not None for s in scene.scans)
    for i, scan in enumerate(scene.scans):
        check_points(scan.points, f"scan {i}")
        write_bin(root / "scans" / f"{i:06d}.bin", scan.points, scan.intensity)
    write_kitti_poses(root / "poses.txt", scene.poses)
    if scene.gt_poses is not None:
        write_kitti_poses(root / "poses_gt.txt", scene.gt_poses)
    vertices = {i: scene.poses[i] for i in range(len(scene))}
    write_g2o(root / "graph.g2o", G2OGraph(vertices, [(e.target, e.source, e.T, e.information) for e in scene.edges]))
    meta = {
        "format": FORMAT_VERSION,
        "name": scene.name,
        "n_scans": len(scene),
        "intensity": has_intensity,
        "ground_truth": scene.gt_poses is not None,
        "sensor": scene.sensor.to_dict(),
        "loop_edges": [[e.target, e.source] for e in scene.edges if e.kind == "loop"],
        "timestamps": None if scene.timestamps is None else [float(t) for t in scene.timestamps],
        "speeds": None if scene.speeds is None else [float(v) for v in scene.speeds],
        "meta": scene.meta,
    }
    (root / "scene.yaml").write_text(yaml.safe_dump(meta, sort_keys=False))


def save_scene(scene: Scene, out: str | Path) -> Path:
    """Write a scene folder atomically (a failed write leaves no folder behind)."""
    scene.validate()
    with atomic_dir(out) as tmp:
        _write_contents(scene, tmp)
    return Path(out)


def load_scene(root: str | Path) -> Scene:
    """Read a native scene folder; scans are read lazily."""
    root = Path(root)
    meta_path = root / "scene.yaml"
    if not meta_path.is_file():
        raise FactError("not a scene folder (no scene.yaml)", root)
    meta = read_mapping(meta_path, "scene.yaml")
    if meta.get("format") != FORMAT_VERSION:
        raise FactError(f"unknown scene format (expected {FORMAT_VERSION})", meta_path)
    n = meta.get("n_scans")
    if isinstance(n, bool) or not isinstance(n, int) or n < 1:
        raise FactError(f"n_scans must be a positive integer, not {n!r}", meta_path)
    poses = read_kitti_poses(root / "poses.txt")  # first: the count checked before any per-scan work
    if len(poses) != n:
        raise FactError(f"{len(poses)} poses for {n} scans", root / "poses.txt")
    files = [root / "scans" / f"{i:06d}.bin" for i in range(n)]
    missing = [f for f in files if not f.is_file()]
    if missing:
        raise FactError(f"{len(missing)} of {n} scan files missing, first {missing[0].name}", root / "scans")
    gt = None
    if meta.get("ground_truth"):
        gt = read_kitti_poses(root / "poses_gt.txt")
        if len(gt) != n:
            raise FactError(f"{len(gt)} poses for {n} scans", root / "poses_gt.txt")
    graph = read_g2o(root / "graph.g2o")
    with naming(meta_path):
        loops = _loop_pairs(meta.get("loop_edges"))
        edges = [Edge(a, b, T, "loop" if (a, b) in loops else "odometry", info) for a, b, T, info in graph.edges]
        scene = Scene(
            scans=folder_scans(files, bool(meta.get("intensity"))),
            poses=poses,
            edges=edges,
            sensor=SensorModel.from_dict(meta.get("sensor")),
            gt_poses=gt,
            name=str(meta.get("name", root.name)),
            timestamps=_numbers(meta.get("timestamps"), n, "timestamps"),
            meta=_mapping(meta.get("meta")),
            speeds=_numbers(meta.get("speeds"), n, "speeds"),
        )
        scene.validate()
    return scene


def _loop_pairs(value) -> set[tuple[int, int]]:
    """scene.yaml's loop_edges as (target, source) pairs."""
    pairs = value or []
    if not isinstance(pairs, list) or not all(
        isinstance(p, list) and len(p) == 2 and all(isinstance(i, int) for i in p) for p in pairs
    ):
        raise FactError("loop_edges must be a list of [target, source] scan indices")
    return {(a, b) for a, b in pairs}


def _numbers(value, n: int, what: str) -> np.ndarray | None:
    """scene.yaml's per-scan timestamps or speeds: None, or n finite numbers."""
    if value is None:
        return None
    try:
        v = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError, OverflowError):
        v = None
    if v is None or v.shape != (n,) or not np.isfinite(v).all():
        raise FactError(f"{what} must be a list of {n} finite numbers (one per scan)")
    return v


def _mapping(value) -> dict:
    if not isinstance(value, dict | None):
        raise FactError("meta must be a mapping")
    return value or {}
