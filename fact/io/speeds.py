"""Vehicle speeds over ground per scan (Scene.speeds, m/s) from a source beside the lidar.

Accepted by ``read_speeds``:

- a text file (``#`` comments, whitespace or comma separated) of one column, one speed per scan, or two
  columns ``time speed`` (seconds, m/s; any order) interpolated linearly at the scan timestamps;
- a KITTI raw ``oxts`` folder (or its ``data/`` subfolder): one ``NNNNNNNNNN.txt`` per scan, a row of 30 numbers
  ``lat lon alt roll pitch yaw vn ve vf vl vu ...``; the speed is hypot(vf, vl).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.io.numbers import finite_floats, text_lines
from fact.io.scene import check_speeds

MARGIN_S = 0.5  # scans this close outside a time-speed series take its end value
OXTS_VALUES = 30
OXTS_VF, OXTS_VL = 8, 9  # forward and leftward velocity columns (m/s) of a KITTI oxts row


def read_speeds(
    path: str | Path, n: int, timestamps: np.ndarray | None = None, sel: Sequence[int] | None = None
) -> np.ndarray:
    """(len(sel) or n,) speeds in m/s of the scans from a speeds file or a KITTI oxts folder.

    ``timestamps`` (s) are those of the scans returned, needed by a two-column file. With ``sel`` (the scans
    kept of n), per-scan speeds may cover all n scans or just the kept ones, as poses do. FactError on bad input.
    """
    path = Path(path)
    if path.is_dir():
        per_scan = read_oxts_speeds(path)
    elif path.is_file():
        cols = _read_columns(path)
        if cols.shape[1] == 2:
            if timestamps is None:
                raise FactError(
                    "time-speed rows need scan timestamps (TUM poses, times.txt); the scans have none", path
                )
            return interpolate_speeds(cols[:, 0], cols[:, 1], timestamps, path)
        per_scan = cols[:, 0]
    else:
        raise FactError("speeds file not found", path)
    k = n if sel is None else len(sel)
    if sel is not None and len(per_scan) == n:
        per_scan = per_scan[list(sel)]
    if len(per_scan) != k:
        selected = "" if k == n else f" ({k} selected)"
        what = "speeds" if path.is_file() else "oxts files"
        raise FactError(f"{len(per_scan)} {what} for {n} scans{selected}", path)
    check_speeds(per_scan, k)
    return per_scan


def interpolate_speeds(times: np.ndarray, speeds: np.ndarray, at: np.ndarray, path: str | Path) -> np.ndarray:
    """Speeds of a (time, speed) series, linearly interpolated at times ``at``; FactError when scans lie more
    than MARGIN_S outside the series' time range."""
    order = np.argsort(times, kind="stable")
    t, v, at = np.asarray(times, float)[order], np.asarray(speeds, float)[order], np.asarray(at, float)
    if not len(t):
        raise FactError("no speeds", path)
    if (bad := np.flatnonzero(~np.isfinite(v) | (v < 0))).size:
        raise FactError(f"speeds must be finite and >= 0 m/s (found {v[bad[0]]} at t={t[bad[0]]} s)", path)
    out = (at < t[0] - MARGIN_S) | (at > t[-1] + MARGIN_S)
    if out.any():
        i = int(np.flatnonzero(out)[0])
        raise FactError(
            f"{int(out.sum())} of {len(at)} scans lie outside the speeds' time range {t[0]:.3f}..{t[-1]:.3f} s "
            f"(first: scan {i} at {at[i]:.3f} s); are the times on the scans' clock?",
            path,
        )
    return np.interp(at, t, v)


def read_oxts_speeds(folder: str | Path) -> np.ndarray:
    """hypot(vf, vl) of each file of a KITTI raw oxts folder (or its data/ subfolder), in file-name order."""
    folder = Path(folder)
    data = folder / "data" if (folder / "data").is_dir() else folder
    files = sorted(f for f in data.glob("*.txt") if f.stem.isdigit())
    if not files:
        raise FactError("no oxts files (0000000000.txt ...) in folder", data)
    speeds = np.empty(len(files))
    for k, f in enumerate(files):
        rows = [(n, line.split()) for n, line in enumerate(text_lines(f), start=1) if line.split()]
        if len(rows) != 1 or len(rows[0][1]) != OXTS_VALUES:
            found = f"{len(rows)} rows" if len(rows) != 1 else f"{len(rows[0][1])} values"
            raise FactError(f"an oxts file is one row of {OXTS_VALUES} values, found {found}", f)
        v = finite_floats(rows[0][1], f, rows[0][0])
        speeds[k] = np.hypot(v[OXTS_VF], v[OXTS_VL])
    return speeds


def _read_columns(path: Path) -> np.ndarray:
    """(rows, 1 or 2) numbers of a speeds text file; the last column must be finite, non-negative speeds."""
    rows, width = [], None
    for n, line in enumerate(text_lines(path), start=1):
        fields = [f for f in re.split(r"[,\s]+", line.split("#", 1)[0].strip()) if f]
        if not fields:
            continue
        if len(fields) not in (1, 2):
            raise FactError(f"expected 1 value (speed) or 2 (time speed), found {len(fields)}", path, n)
        if width is not None and len(fields) != width:
            raise FactError(f"expected {width} values like the rows above, found {len(fields)}", path, n)
        width, vals = len(fields), finite_floats(fields, path, n)
        if vals[-1] < 0:
            raise FactError(f"speed {vals[-1]} m/s is negative (a speed over ground is >= 0)", path, n)
        rows.append(vals)
    if not rows:
        raise FactError("no speeds in file", path)
    return np.array(rows)
