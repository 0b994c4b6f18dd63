"""The KITTI odometry layout: velodyne scans, calib.txt (Tr velodyne->cam0), times.txt and cam0 poses.

    ROOT/sequences/XX/velodyne/NNNNNN.bin   float32 x, y, z, reflectance
    ROOT/sequences/XX/calib.txt             P0..P3 and ``Tr:`` (12 numbers, velodyne -> cam0)
    ROOT/sequences/XX/times.txt             seconds, one per scan (optional)
    ROOT/poses/XX.txt                       ground-truth cam0 poses, KITTI 3x4 (optional)

A cam0 pose P becomes the lidar pose inv(Tr) @ P @ Tr.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.io.assemble import check_count, frame_indices, graph_edges, scene_from_files
from fact.io.deskewing import Deskew
from fact.io.importers import Option
from fact.io.kitti_poses import read_kitti_poses, write_kitti_poses
from fact.io.numbers import finite_floats, text_lines
from fact.io.pointbin import write_bin
from fact.io.scene import Odometry, Scene, atomic_dir
from fact.io.speeds import read_speeds
from fact.sensors import get_sensor

TR_LABELS = ("Tr:", "Tr_velo_to_cam:")


def read_calib_tr(path: str | Path) -> np.ndarray:
    """The 4x4 velodyne->cam0 transform from the ``Tr:`` line of a KITTI calib.txt."""
    path = Path(path)
    if not path.is_file():
        raise FactError("calibration file not found", path)
    for n, line in enumerate(text_lines(path), start=1):
        fields = line.split()
        if fields and fields[0] in TR_LABELS:
            if len(fields) != 13:
                raise FactError(f"Tr needs 12 values (a 3x4 matrix), found {len(fields) - 1}", path, n)
            Tr = np.eye(4)
            Tr[:3, :4] = finite_floats(fields[1:], path, n).reshape(3, 4)
            if abs(np.linalg.det(Tr[:3, :3]) - 1.0) > 1e-3:
                raise FactError("Tr rotation is not a rotation (determinant != 1)", path, n)
            return Tr
    raise FactError("no 'Tr:' line (velodyne to cam0 transform)", path)


def cam_to_lidar(poses_cam: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """Lidar poses inv(Tr) @ P @ Tr from cam0 poses P."""
    return np.linalg.inv(Tr) @ poses_cam @ Tr


def lidar_to_cam(poses_lidar: np.ndarray, Tr: np.ndarray) -> np.ndarray:
    """Cam0 poses Tr @ T @ inv(Tr) from lidar poses T (inverse of ``cam_to_lidar``)."""
    return Tr @ poses_lidar @ np.linalg.inv(Tr)


def read_times(path: Path) -> np.ndarray:
    """Timestamps in seconds, one per line."""
    vals = []
    for n, line in enumerate(text_lines(path), start=1):
        fields = line.split()
        if not fields:
            continue
        if len(fields) != 1:
            raise FactError(f"expected 1 value (seconds), found {len(fields)}", path, n)
        vals.append(finite_floats(fields, path, n)[0])
    return np.asarray(vals, dtype=np.float64)


def _sequence_name(root: Path, sequence: str | int) -> str:
    seq = f"{sequence:02d}" if isinstance(sequence, int) else str(sequence)
    if not (root / "sequences" / seq).is_dir() and seq.isdigit() and (root / "sequences" / seq.zfill(2)).is_dir():
        seq = seq.zfill(2)
    if not (root / "sequences" / seq).is_dir():
        have = sorted(p.name for p in (root / "sequences").glob("*") if p.is_dir())
        raise FactError(f"no sequence {seq!r} (found: {', '.join(have) or 'none'})", root / "sequences")
    return seq


def _lidar_poses(path: Path, Tr: np.ndarray, n_all: int, sel: range) -> np.ndarray:
    """Lidar poses of the selected scans from a cam0 poses file covering all scans or just the selection."""
    cam = read_kitti_poses(path)
    if len(cam) == n_all:
        cam = cam[list(sel)]
    elif len(cam) != len(sel):
        raise FactError(f"{len(cam)} poses for {n_all} scans ({len(sel)} selected)", path)
    return cam_to_lidar(cam, Tr)


def import_kitti(
    root: str | Path,
    sequence: str | int,
    poses_path: str | Path | None = None,
    sensor: str = "hdl64",
    first: int = 0,
    last: int | None = None,
    step: int = 1,
    odometry: Odometry | None = None,
    graph_path: str | Path | None = None,
    speeds_path: str | Path | None = None,
    deskew: Deskew | bool | None = None,
) -> Scene:
    """Scene from a KITTI odometry sequence; scans first..last (inclusive) by step.

    Ground truth comes from ROOT/poses/XX.txt when present; estimated poses from ``poses_path``
    (KITTI cam0 convention), else from ``odometry(scans, sensor)``. ``graph_path``: a g2o pose graph
    in the lidar frame over all the sequence's scans or the selected ones (folder.graph_edges).
    ``speeds_path``: speeds over ground (fact.io.speeds), e.g. the raw drive's oxts folder, per scan of the
    sequence or of the selection, or time-speed rows on the clock of times.txt. ``deskew`` is refused: the
    velodyne .bin scans carry no per-point times.
    """
    root = Path(root)
    if deskew:
        raise FactError("KITTI velodyne .bin scans have no per-point times: nothing to deskew (leave out --deskew)",
                        root)  # fmt: skip
    if not (root / "sequences").is_dir():
        raise FactError("not a KITTI odometry root (no sequences/ folder)", root)
    seq = _sequence_name(root, sequence)
    seq_dir = root / "sequences" / seq
    files = sorted((seq_dir / "velodyne").glob("*.bin"))
    if not files:
        raise FactError("no .bin scans", seq_dir / "velodyne")
    sel = frame_indices(len(files), first, last, step)
    Tr = read_calib_tr(seq_dir / "calib.txt")
    gt_path = root / "poses" / f"{seq}.txt"
    gt = _lidar_poses(gt_path, Tr, len(files), sel) if gt_path.is_file() else None
    poses = None if poses_path is None else _lidar_poses(Path(poses_path), Tr, len(files), sel)
    if poses is None and odometry is None:
        raise FactError(f"sequence {seq} needs estimated poses: give a poses file or run odometry", seq_dir)
    timestamps = None
    if (seq_dir / "times.txt").is_file():
        times = read_times(seq_dir / "times.txt")
        check_count(len(times), len(files), seq_dir / "times.txt", "timestamps")
        timestamps = times[list(sel)]
    meta = {"source": "kitti", "root": str(root), "sequence": seq, "first": first, "last": last, "step": step}
    edges = None
    if graph_path is not None:
        edges, meta["graph"] = graph_edges(graph_path, len(files), sel), str(graph_path)
    speeds = None
    if speeds_path is not None:
        speeds, meta["speeds"] = read_speeds(speeds_path, len(files), timestamps, sel), str(speeds_path)
    return scene_from_files(
        [files[i] for i in sel],
        get_sensor(sensor),
        poses=poses,
        gt_poses=gt,
        timestamps=timestamps,
        speeds=speeds,
        odometry=odometry,
        edges=edges,
        name=f"kitti-{seq}",
        meta=meta,
    )


def write_kitti_sequence(scene: Scene, root: str | Path, sequence: str | int, Tr: np.ndarray) -> Path:
    """Write a scene in the KITTI odometry layout (ground-truth poses, if any, as cam0 poses); returns the sequence folder."""
    root = Path(root)
    seq = f"{sequence:02d}" if isinstance(sequence, int) else str(sequence)
    (root / "sequences").mkdir(parents=True, exist_ok=True)
    with atomic_dir(root / "sequences" / seq) as tmp:
        (tmp / "velodyne").mkdir()
        for i, scan in enumerate(scene.scans):
            write_bin(tmp / "velodyne" / f"{i:06d}.bin", scan.points, scan.intensity)
        tr_text = " ".join(repr(float(v)) for v in Tr[:3, :4].ravel())
        dummy = " ".join(["0.0"] * 12)
        calib = [f"P{k}: {dummy}" for k in range(4)] + [f"Tr: {tr_text}"]
        (tmp / "calib.txt").write_text("\n".join(calib) + "\n")
        ts = scene.timestamps if scene.timestamps is not None else np.arange(len(scene)) / scene.sensor.rate_hz
        (tmp / "times.txt").write_text("\n".join(repr(float(t)) for t in ts) + "\n")
    if scene.gt_poses is not None:
        (root / "poses").mkdir(exist_ok=True)
        tmp_poses = root / "poses" / f".{seq}.txt.tmp"
        write_kitti_poses(tmp_poses, lidar_to_cam(scene.gt_poses, Tr))
        os.replace(tmp_poses, root / "poses" / f"{seq}.txt")
    return root / "sequences" / seq


# The importer interface (fact.io.importers).
NAME = "kitti"
SUMMARY = "KITTI odometry layout: velodyne bins, calib.txt (Tr), poses/XX.txt ground truth."
SOURCE = "KITTI odometry root (holds sequences/ and optionally poses/)"
OPTIONS = (
    Option("sequence", str, "00", "sequence number, e.g. 00"),
    Option("poses", Path | None, None, "estimated trajectory, KITTI camera convention (default: odometry)"),
    Option("sensor", str, "hdl64", "sensor preset (`fact sensor list`) or sensor file SENSOR.yaml"),
    Option("first", int, 0, "first scan index"),
    Option("last", int | None, None, "last scan index (inclusive)"),
    Option("step", int, 1, "keep every step-th scan"),
    Option("odometry", str, "icp_p2l", "odometry when --poses is not given: icp_p2l, gicp or kiss"),
    Option("graph", Path | None, None, "pose graph (g2o, lidar frame) whose edges to score; default consecutive"),
    Option("speeds", Path | None, None, "speeds file (one per scan, or time speed rows) or KITTI oxts folder"),
    Option("deskew", bool, False, "deskew by per-point times: refused, KITTI .bin scans have none"),
)


def read_scene(source: Path, *, sequence: str = "00", poses: Path | None = None, odometry: Odometry | None = None,
               graph: Path | None = None, speeds: Path | None = None, **options) -> Scene:  # fmt: skip
    """import_kitti with the command's option names; the odometry runs only without --poses."""
    return import_kitti(source, sequence, poses_path=poses, odometry=None if poses else odometry, graph_path=graph,
                        speeds_path=speeds, **options)  # fmt: skip
