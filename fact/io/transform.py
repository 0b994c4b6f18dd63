"""A rigid transform in a text file: 12 numbers (3x4, row-major, as KITTI writes poses) or 16 (4x4)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.geometry import nearest_rigid


def read_transform(path: str | Path) -> np.ndarray:
    """The 4x4 transform in ``path``; non-finite numbers, a wrong count or a non-rigid matrix are refused."""
    try:
        vals = np.loadtxt(path, dtype=np.float64).reshape(-1)
    except (ValueError, OSError) as e:
        raise FactError(f"cannot read a transform: {e}", path) from None
    if vals.size not in (12, 16) or not np.all(np.isfinite(vals)):
        raise FactError(f"transform must hold 12 or 16 finite numbers, found {vals.size}", path)
    T = np.eye(4)
    T[: vals.size // 4] = vals.reshape(-1, 4)
    if vals.size == 16 and not np.allclose(T[3], [0, 0, 0, 1]):
        raise FactError(f"the last row of a 4x4 transform must be 0 0 0 1, found {T[3].tolist()}", path)
    try:
        return nearest_rigid(T)
    except ValueError as e:
        raise FactError(f"transform: {e}", path) from None
