"""Export a scene: the merged voxel map (PLY, PCD), poses (KITTI, TUM) and the pose graph (g2o)."""

from __future__ import annotations

import os
import uuid
from collections.abc import Iterable
from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.io.g2o import G2OGraph, write_g2o
from fact.io.kitti_poses import write_kitti_poses
from fact.io.pointcloud import write_pcd, write_ply
from fact.io.scene import Scene
from fact.io.tum import write_tum

EXPORT_FILES = {
    "ply": "map.ply",
    "pcd": "map.pcd",
    "kitti": "poses_kitti.txt",
    "tum": "poses_tum.txt",
    "g2o": "graph.g2o",
}
FOLD_ROWS = 4_000_000  # pending voxel rows merged into the running map at once
_KEY_BITS = 21  # voxel index per axis packed into one int64: +-2^20 voxels
_KEY_OFFSET = 1 << (_KEY_BITS - 1)


def _voxel_keys(points: np.ndarray, voxel_m: float) -> np.ndarray:
    idx = np.floor(points / voxel_m).astype(np.int64) + _KEY_OFFSET
    if idx.min() < 0 or idx.max() >= (1 << _KEY_BITS):
        raise FactError(
            f"map extent too large for a {voxel_m} m voxel grid (at most {_KEY_OFFSET} voxels from the origin)"
        )
    return (idx[:, 0] << (2 * _KEY_BITS)) | (idx[:, 1] << _KEY_BITS) | idx[:, 2]


def _reduce(keys: np.ndarray, sums: np.ndarray, counts: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge rows with equal voxel keys by adding their sums (columns x, y, z, intensity) and counts."""
    uniq, inv = np.unique(keys, return_inverse=True)
    out = np.column_stack([np.bincount(inv, weights=sums[:, c], minlength=len(uniq)) for c in range(sums.shape[1])])
    return uniq, out, np.bincount(inv, weights=counts, minlength=len(uniq))


def _fold(parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    return _reduce(*(np.concatenate([part[k] for part in parts]) for k in range(3)))


def merged_map(scene: Scene, voxel_m: float, poses: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray | None]:
    """All scans in the world frame, one centroid per voxel (float64 points, float32 mean intensity or None).

    ``poses`` defaults to the scene's estimated poses; ``voxel_m <= 0`` keeps every point.
    """
    poses = scene.poses if poses is None else np.asarray(poses, dtype=np.float64)
    if len(poses) != len(scene):
        raise FactError(f"{len(poses)} poses for {len(scene)} scans")
    has_intensity = False  # found while iterating: scans may be read lazily, once each
    state: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # the running map, at most one part
    pending: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # per-scan voxel sums not yet merged
    for scan, T in zip(scene.scans, poses, strict=True):
        if not len(scan.points):
            continue
        has_intensity |= scan.intensity is not None
        p = scan.points.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
        inten = np.zeros(len(p)) if scan.intensity is None else scan.intensity.astype(np.float64)
        rows = np.column_stack([p, inten])
        if voxel_m <= 0:
            pending.append((np.empty(0, np.int64), rows, np.empty(0)))
            continue
        pending.append(_reduce(_voxel_keys(p, voxel_m), rows, np.ones(len(p))))
        if sum(len(k) for k, _, _ in pending) > FOLD_ROWS:  # bound memory: fold into the running map
            state, pending = [_fold(state + pending)], []
    if not state and not pending:
        raise FactError("scene has no points to merge")
    if voxel_m <= 0:
        rows = np.concatenate([r for _, r, _ in pending])
        return rows[:, :3], rows[:, 3].astype(np.float32) if has_intensity else None
    _, sums, counts = _fold(state + pending)
    mean = sums / counts[:, None]
    return mean[:, :3], mean[:, 3].astype(np.float32) if has_intensity else None


def _timestamps(scene: Scene) -> np.ndarray:
    return scene.timestamps if scene.timestamps is not None else np.arange(len(scene)) / scene.sensor.rate_hz


def export_scene(
    scene: Scene,
    out_dir: str | Path,
    voxel_m: float = 0.2,
    formats: Iterable[str] = tuple(EXPORT_FILES),
    *,
    poses: np.ndarray | None = None,
    colors: np.ndarray | None = None,
    binary: bool = True,
) -> dict[str, Path]:
    """Write the chosen exports into ``out_dir`` (each file replaced atomically); returns format -> path.

    ``poses`` (default: the scene's estimated poses) place the map and go into the pose files and
    the graph's vertices; ``colors`` (M,3) uint8 colour the merged map's points. map.ply keeps
    float64 coordinates, map.pcd has float32 ones (what PCL and Open3D read).
    """
    formats = list(formats)
    unknown = [f for f in formats if f not in EXPORT_FILES]
    if unknown:
        raise FactError(f"unknown export format {unknown[0]!r} (choose from {', '.join(EXPORT_FILES)})")
    poses = scene.poses if poses is None else np.asarray(poses, dtype=np.float64)
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    points = intensity = None
    if "ply" in formats or "pcd" in formats:
        points, intensity = merged_map(scene, voxel_m, poses)
    tag = uuid.uuid4().hex[:8]
    written: dict[str, tuple[Path, Path]] = {}
    try:
        for fmt in formats:
            final = out_dir / EXPORT_FILES[fmt]
            tmp = out_dir / f".{tag}.{final.name}"
            written[fmt] = (tmp, final)
            if fmt == "ply":
                write_ply(tmp, points, intensity, colors, binary=binary)
            elif fmt == "pcd":  # float32 like PCL's PointXYZI: Open3D reads no double PCD fields
                write_pcd(tmp, points.astype(np.float32), intensity, colors, binary=binary)
            elif fmt == "kitti":
                write_kitti_poses(tmp, poses)
            elif fmt == "tum":
                write_tum(tmp, _timestamps(scene), poses)
            else:
                edges = [(e.target, e.source, e.T, e.information) for e in scene.edges]
                write_g2o(tmp, G2OGraph({i: poses[i] for i in range(len(poses))}, edges))
    except BaseException:
        for tmp, _ in written.values():
            tmp.unlink(missing_ok=True)
        raise
    for tmp, final in written.values():
        os.replace(tmp, final)
    return {fmt: final for fmt, (_, final) in written.items()}
