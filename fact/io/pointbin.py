"""Binary scans of float32 records: KITTI's (x, y, z, intensity; 16 bytes a point) and nuScenes' (x, y, z,
intensity, ring; 20 bytes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError


def check_points(points: np.ndarray, path: str | Path) -> None:
    """Refuse empty scans and NaN/inf coordinates."""
    if len(points) == 0:
        raise FactError("scan holds no points", path)
    if not np.all(np.isfinite(points)):
        bad = int((~np.isfinite(points).all(axis=1)).sum())
        raise FactError(f"scan holds {bad} points with NaN or inf coordinates", path)


def read_records(path: str | Path, fields: tuple[str, ...]) -> np.ndarray:
    """Read a file of little-endian float32 records with the given fields; (N, len(fields)), checked."""
    path = Path(path)
    if not path.is_file():
        raise FactError("scan file not found", path)
    size, rec = path.stat().st_size, 4 * len(fields)
    if size % rec:
        raise FactError(f"size {size} bytes is not a multiple of {rec} (float32 {', '.join(fields)})", path)
    data = np.fromfile(path, dtype="<f4").reshape(-1, len(fields))
    check_points(data[:, :3], path)
    return data


def read_bin(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a .bin scan: (N,3) float32 points and (N,) float32 intensity."""
    data = read_records(path, ("x", "y", "z", "intensity"))
    return np.ascontiguousarray(data[:, :3]), np.ascontiguousarray(data[:, 3])


def write_bin(path: str | Path, points: np.ndarray, intensity: np.ndarray | None = None) -> None:
    """Write a .bin scan; missing intensity is written as zeros."""
    data = np.zeros((len(points), 4), dtype="<f4")
    data[:, :3] = points
    if intensity is not None:
        data[:, 3] = intensity
    data.tofile(path)


def read_nuscenes_bin(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a nuScenes .pcd.bin scan: (N,3) float32 points and (N,) float32 intensity (ring dropped)."""
    data = read_records(path, ("x", "y", "z", "intensity", "ring"))
    return np.ascontiguousarray(data[:, :3]), np.ascontiguousarray(data[:, 3])


def write_nuscenes_bin(
    path: str | Path, points: np.ndarray, intensity: np.ndarray | None = None, ring: np.ndarray | None = None
) -> None:
    """Write a nuScenes .pcd.bin scan; missing intensity and ring are zeros."""
    data = np.zeros((len(points), 5), dtype="<f4")
    data[:, :3] = points
    if intensity is not None:
        data[:, 3] = intensity
    if ring is not None:
        data[:, 4] = ring
    data.tofile(path)
