"""Text lines and the numbers read from their fields, as every text format here reads them."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError


def text_lines(path: Path) -> list[str]:
    """The lines of a UTF-8 text file; a clear error naming the file when it is not text."""
    try:
        return path.read_text(encoding="utf-8").splitlines()
    except UnicodeDecodeError as exc:
        raise FactError(f"not a text file (byte {exc.start} is not UTF-8)", path) from None


def finite_floats(fields: list[str], path: Path, n: int) -> np.ndarray:
    """The fields as finite floats; a clear error naming the file and line ``n`` otherwise."""
    try:
        vals = np.array([float(f) for f in fields])
    except ValueError:
        raise FactError("expected numbers", path, n) from None
    if not np.all(np.isfinite(vals)):
        raise FactError("values must be finite", path, n)
    return vals


def unit_quaternion(q: np.ndarray, path: Path, n: int | None = None) -> np.ndarray:
    """Four numbers scaled to unit length (without overflow for huge ones); a clear error when they are not finite
    or their length is (near) zero."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise FactError("a quaternion needs 4 finite values", path, n)
    scale = float(np.abs(q).max())
    if scale < 1e-9:
        raise FactError("quaternion has zero length", path, n)
    return q / scale / np.linalg.norm(q / scale)
