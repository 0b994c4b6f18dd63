"""KITTI trajectory text: one pose per line, the top 3x4 of T_world_frame, row-major, 12 numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.geometry import nearest_rigid
from fact.io.numbers import text_lines


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """Read a KITTI poses file into an (N,4,4) float64 array."""
    path = Path(path)
    if not path.is_file():
        raise FactError("poses file not found", path)
    poses = []
    for n, line in enumerate(text_lines(path), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 12:
            raise FactError(f"expected 12 values (a 3x4 pose), found {len(fields)}", path, n)
        try:
            vals = np.array([float(f) for f in fields])
        except ValueError:
            raise FactError("pose values must be numbers", path, n) from None
        if not np.all(np.isfinite(vals)):
            raise FactError("pose values must be finite", path, n)
        T = np.eye(4)
        T[:3, :4] = vals.reshape(3, 4)
        try:
            poses.append(nearest_rigid(T))  # printed decimals leave ~1e-7: made exact
        except ValueError as e:
            raise FactError(f"pose: {e}", path, n) from None
    if not poses:
        raise FactError("poses file holds no poses", path)
    return np.stack(poses)


def write_kitti_poses(path: str | Path, poses: np.ndarray) -> None:
    """Write (N,4,4) poses as KITTI text with full float64 precision (exact round trip)."""
    lines = [" ".join(repr(float(v)) for v in T[:3, :4].ravel()) for T in poses]
    Path(path).write_text("\n".join(lines) + "\n")
