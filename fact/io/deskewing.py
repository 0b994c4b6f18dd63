"""Deskewing at import (``--deskew``): scans with per-point times mapped into the frame of their scan time.

The native scene folder keeps no per-point times, so a scene is deskewed here or never. The deskewing itself is
the mapping stage's (fact.mapping.odometry.deskew_scans, by the motion of each scan's neighbouring poses), which
fact.io may not import: the caller passes it in, as it passes the odometry. With poses given, the scans are
deskewed by them; with odometry, it runs on the raw scans, the scans are deskewed by its poses, it runs again on
those, and the scene keeps the raw scans deskewed by the second run's poses. The scans stay lazy: each is
deskewed when it is read (DeskewedScans).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import numpy as np

from fact.errors import FactError
from fact.io.scene import Edge, Odometry, Scan, scan_clock
from fact.sensors import SensorModel

# (scans, poses (N,4,4), scan times (N,) s) -> the scans deskewed: fact.mapping.odometry.deskew_scans.
Deskew = Callable[[Sequence[Scan], np.ndarray, np.ndarray], Sequence[Scan]]
NO_TIMES = "no per-point times in these scans: nothing to deskew"
_EMPTY = Scan(np.zeros((0, 3), np.float32))  # no times: deskew_scans hands it back as it is


def as_deskew(deskew: Deskew | bool | None) -> Deskew | None:
    """The deskewing function of an importer's ``deskew`` argument (None: off). True alone is not one: the
    caller resolves the flag to fact.mapping.odometry.deskew_scans (fact.io.importers.Option)."""
    if deskew is None or deskew is False:
        return None
    if not callable(deskew):
        raise TypeError("deskew must be the deskewing function (fact.mapping.odometry.deskew_scans), not "
                        f"{deskew!r}: fact.io does not import fact.mapping")  # fmt: skip
    return deskew


def deskew_times(sensor: SensorModel, n: int, timestamps: np.ndarray | None = None) -> np.ndarray:
    """The scans' times (s) for the motion (fact.io.scene.scan_clock); they must increase."""
    if (clock := scan_clock(timestamps, sensor, n)) is None:
        raise FactError(f"deskewing needs the scan times: no timestamps, and sensor {sensor.name} has no rate")
    times = clock[0]
    if (bad := np.flatnonzero(~(np.diff(times) > 0))).size:
        k = int(bad[0])
        raise FactError(f"deskewing needs increasing scan times (scans {k} and {k + 1}: {times[k]} and "
                        f"{times[k + 1]} s)")  # fmt: skip
    return times


class DeskewedScans(Sequence):
    """Scans deskewed on access by ``deskew`` with the poses and times of the whole sequence."""

    def __init__(self, scans: Sequence[Scan], poses: np.ndarray, times: np.ndarray, deskew: Deskew):
        self.base, self.poses, self.times, self._deskew = scans, np.asarray(poses), np.asarray(times), deskew

    def __len__(self) -> int:
        return len(self.base)

    def __getitem__(self, i):
        if isinstance(i, slice):
            return [self[k] for k in range(*i.indices(len(self)))]
        n = len(self)
        i = i + n if i < 0 else i
        if not 0 <= i < n:
            raise IndexError(i)
        # A scan's twist comes from its neighbours' poses (one-sided at the ends): the window of scan i and its
        # neighbours, with empty stand-ins for them, gives deskew_scans the same twist for scan i alone.
        lo, hi = max(i - 1, 0), min(i + 2, n)
        window = [self.base[i] if k == i else _EMPTY for k in range(lo, hi)]
        return self._deskew(window, self.poses[lo:hi], self.times[lo:hi])[i - lo]


def deskew_import(
    scans: Sequence[Scan],
    sensor: SensorModel,
    deskew: Deskew,
    *,
    poses: np.ndarray | None,
    timestamps: np.ndarray | None,
    odometry: Odometry | None,
) -> tuple[Sequence[Scan], np.ndarray, list[Edge] | None]:
    """The scans deskewed (see the module notes), their poses, and the odometry's edges when it ran (else None)."""
    times = deskew_times(sensor, len(scans), timestamps)
    if not any(s.times is not None for s in scans):
        raise FactError(NO_TIMES)
    edges = None
    if poses is None:
        if odometry is None:
            raise FactError("no estimated poses: give a poses file or run odometry")
        raw_poses, _ = odometry(scans, sensor)
        poses, edges = odometry(DeskewedScans(scans, raw_poses, times, deskew), sensor)
    return DeskewedScans(scans, poses, times, deskew), np.asarray(poses), edges
