"""Per-point firing times of a lidar scan: a file's time field as float32 seconds from the scan's time.

The field is the first of TIME_FIELDS a cloud has. Integer fields are nanoseconds (Ouster ``t``: uint32 from the
sweep start; Livox ``offset_time``), float fields seconds. Values that look absolute (median above ABSOLUTE_S,
e.g. Hesai or Velodyne epoch stamps) have the scan's timestamp subtracted, or, where no timestamp is known, the
median point time. Relative values are kept as offsets from the scan's timestamp, as given, when one is known;
without one, offsets from the sweep start (all >= 0) are shifted so that the scan's time is the sweep's middle
(the midpoint of their range), the reference fact.mapping.deskew expects. Non-finite times, absolute stamps in
float32 (too coarse for a sweep) and times more than MAX_OFFSET_S from the scan's time (two clocks) are refused.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np

from fact.errors import FactError

TIME_FIELDS = ("time", "t", "timestamp", "offset_time")
ABSOLUTE_S = 1e5  # above this a time is a stamp on a clock (epoch), not an offset within a sweep
MAX_OFFSET_S = 10.0  # a sweep lasts ~0.1 s: further from the scan's time, the point times are on another clock


def time_field(names: Iterable[str]) -> str | None:
    """The per-point time field among a cloud's field names (the first of TIME_FIELDS), or None."""
    names = set(names)
    return next((n for n in TIME_FIELDS if n in names), None)


def point_times(
    raw: np.ndarray, stamp: float | None = None, path: str | Path | None = None, field: str = "time", context: str = ""
) -> np.ndarray:
    """(N,) float32 seconds from the scan's time of a time column as stored (see the module notes); ``stamp`` is the
    scan's timestamp (s) when known. ``path`` and ``context`` name the cloud in a FactError."""
    raw = np.asarray(raw).reshape(-1)
    what = f"{context}point times (field {field!r})"
    if raw.dtype.kind not in "iuf":
        raise FactError(f"{what} are not numbers ({raw.dtype})", path)
    s = raw.astype(np.float64) * (1e-9 if raw.dtype.kind in "iu" else 1.0)
    if (bad := int((~np.isfinite(s)).sum())) > 0:
        raise FactError(f"{what} are not all finite ({bad} of {len(s)})", path)
    if not len(s):
        return s.astype(np.float32)
    if (mid := float(np.median(s))) > ABSOLUTE_S:
        if raw.dtype.kind == "f" and raw.dtype.itemsize == 4:
            raise FactError(f"{what} are absolute stamps in float32, {np.spacing(np.float32(mid)):g} s apart at "
                            f"{mid:.0f} s: too coarse for a sweep (store them as float64)", path)  # fmt: skip
        s = s - (mid if stamp is None else float(stamp))
    elif stamp is None and s.min() >= 0:
        s = s - (s.min() + s.max()) / 2
    if (far := float(np.abs(s).max())) > MAX_OFFSET_S:
        raise FactError(f"{what} reach {far:.6g} s from the scan's time (a sweep lasts about 0.1 s): are they and "
                        "the scan timestamps on one clock?", path)  # fmt: skip
    return s.astype(np.float32)
