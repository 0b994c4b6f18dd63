"""KITTI trajectory text: one pose per line, the top 3x4 of T_world_frame, row-major, 12 numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.geometry import NotARotation, nearest_rigid
from fact.io.numbers import finite_rows, text_lines


def read_kitti_poses(path: str | Path) -> np.ndarray:
    """Read a KITTI poses file into an (N,4,4) float64 array."""
    path = Path(path)
    if not path.is_file():
        raise FactError("poses file not found", path)
    rows, lines = [], []
    for n, line in enumerate(text_lines(path), start=1):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 12:
            raise FactError(f"expected 12 values (a 3x4 pose), found {len(fields)}", path, n)
        rows.append(fields)
        lines.append(n)
    if not rows:
        raise FactError("poses file holds no poses", path)
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    poses[:, :3, :4] = finite_rows(rows, lines, path, 12).reshape(-1, 3, 4)
    try:
        return nearest_rigid(poses)  # printed decimals leave ~1e-7: made exact
    except NotARotation as e:
        raise FactError(f"pose: {e}", path, lines[e.index]) from None


def write_kitti_poses(path: str | Path, poses: np.ndarray) -> None:
    """Write (N,4,4) poses as KITTI text with full float64 precision (exact round trip)."""
    lines = [" ".join(repr(float(v)) for v in T[:3, :4].ravel()) for T in poses]
    Path(path).write_text("\n".join(lines) + "\n")
