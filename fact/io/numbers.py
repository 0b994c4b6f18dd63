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


def finite_rows(rows: list[list[str]], lines: list[int], path: Path, width: int) -> np.ndarray:
    """(n, width) finite floats from n rows of ``width`` fields at once (a pose graph's thousands of lines); the
    error names the first bad row's line, as finite_floats does."""
    if not rows:
        return np.zeros((0, width))
    try:
        vals = np.array(rows, dtype=np.float64).reshape(len(rows), width)
    except ValueError:  # some field is no number: the row by row reading finds which (or accepts what numpy won't)
        vals = np.array([finite_floats(r, path, n) for r, n in zip(rows, lines)])
    bad = ~np.isfinite(vals).all(axis=1)
    if bad.any():
        raise FactError("values must be finite", path, lines[int(np.argmax(bad))])
    return vals


def unit_quaternions(q: np.ndarray, path: Path, lines: list[int] | None = None) -> np.ndarray:
    """Each row of (n, 4) finite numbers scaled to unit length (without overflow for huge ones); a clear error,
    naming the row's line, where a length is (near) zero."""
    q = np.asarray(q, dtype=np.float64).reshape(-1, 4)
    scale = np.abs(q).max(axis=1, initial=0.0)
    if (short := ~(scale >= 1e-9)).any():  # also NaN
        raise FactError("quaternion has zero length", path, None if lines is None else lines[int(np.argmax(short))])
    q = q / scale[:, None]
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def unit_quaternion(q: np.ndarray, path: Path, n: int | None = None) -> np.ndarray:
    """Four numbers scaled to unit length (unit_quaternions); a clear error when they are not finite or their
    length is (near) zero."""
    q = np.asarray(q, dtype=np.float64)
    if q.shape != (4,) or not np.all(np.isfinite(q)):
        raise FactError("a quaternion needs 4 finite values", path, n)
    return unit_quaternions(q, path, [n])[0]
