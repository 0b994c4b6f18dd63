"""TUM trajectory text: one pose per line, ``t tx ty tz qx qy qz qw`` (T_world_frame, quaternion x y z w)."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.geometry import from_quat, to_quat
from fact.io.numbers import finite_floats, text_lines, unit_quaternion


def read_tum(path: str | Path) -> tuple[np.ndarray, np.ndarray]:
    """Read a TUM file into timestamps (N,) and poses (N,4,4), both float64."""
    path = Path(path)
    if not path.is_file():
        raise FactError("poses file not found", path)
    stamps, poses = [], []
    for n, line in enumerate(text_lines(path), start=1):
        fields = line.split()
        if not fields or fields[0].startswith("#"):
            continue
        if len(fields) != 8:
            raise FactError(f"expected 8 values (t tx ty tz qx qy qz qw), found {len(fields)}", path, n)
        v = finite_floats(fields, path, n)
        stamps.append(v[0])
        poses.append(from_quat(v[1:4], unit_quaternion(v[4:8], path, n)))
    if not poses:
        raise FactError("poses file holds no poses", path)
    return np.asarray(stamps, dtype=np.float64), np.stack(poses)


def write_tum(path: str | Path, timestamps: np.ndarray, poses: np.ndarray) -> None:
    """Write timestamps and (N,4,4) poses as TUM text with full float64 precision."""
    if len(timestamps) != len(poses):
        raise ValueError(f"{len(timestamps)} timestamps for {len(poses)} poses")
    lines = []
    for t, T in zip(timestamps, poses, strict=True):
        trans, q = to_quat(T)
        lines.append(" ".join(repr(float(v)) for v in (t, *trans, *q)))
    Path(path).write_text("\n".join(lines) + "\n")
