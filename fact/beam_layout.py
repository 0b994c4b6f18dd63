"""The beam layout read from the scans themselves: how many rings, at which elevations, and which preset fits.

A spinning lidar fires each beam at a fixed elevation, so the elevations of a scan's points (seen from the
sensor, in its own frame) pile up in one narrow peak per beam. The peaks of that histogram are the rings. Two
things smear them and are undone first: points close to the sensor (a beam's origin sits a few centimetres off
the frame's, which tilts near points the most: only points beyond ``MIN_RANGE_M`` count), and a frame origin
above or below the beams' own (an Ouster's sensor frame is 36 mm under its lidar frame): the vertical offset
that makes the peaks sharpest is fitted. Beams that hit nothing (up into an open sky) leave no ring, so a
preset fits when few rings are left over and nearly every beam between the lowest and the highest ring has
its ring (``PresetFit.fits``); of those that fit, the best matches the most beams.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np

from fact.sensors import SENSORS, SensorModel

MIN_RANGE_M = 3.0  # nearer points are left out
BIN_DEG = 0.01  # of the elevation histogram
MAX_OFFSET_M = 0.1  # the vertical offsets tried, +-, every 5 mm
MIN_GAP_DEG = 0.07  # two rings are at least this far apart (the densest preset: 0.167 deg)
# A ring matches a preset beam within 0.3 of the beams' local spacing, kept between 0.08 and 0.2 deg: loose enough
# for one unit's calibration against the data sheet, tight enough that a grid of a similar spacing drifts off.
SPACING_SHARE, MIN_TOLERANCE_DEG, TOLERANCE_DEG = 0.3, 0.08, 0.2
EXTRA = 0.1  # a preset fits when at most this share of the rings match none of its beams ...
SPANNED = 0.85  # ... this share of its beams between the lowest and highest ring have their ring ...
FOUND = 0.3  # ... and so do this share of all its beams


@dataclass(frozen=True)
class BeamLayout:
    """The rings found in some scans."""

    elevations_deg: np.ndarray  # the rings, lowest first
    vertical_offset_m: float  # the height of the beams' origin above the scans' frame origin (fitted)
    n_points: int  # points that counted

    @property
    def beams(self) -> int:
        return len(self.elevations_deg)

    def to_json(self) -> dict:
        return {"beams": self.beams, "elevations_deg": [round(float(e), 3) for e in self.elevations_deg],
                "vertical_offset_m": round(self.vertical_offset_m, 3), "n_points": self.n_points}  # fmt: skip


@dataclass(frozen=True)
class PresetFit:
    """How well a sensor model's beams match the rings found."""

    name: str
    beams: int  # of the sensor model
    found: int  # of its beams with a ring within tolerance
    extra: int  # rings matching none of its beams
    rms_deg: float  # the matched rings' distance to their beams
    spanned: int  # of its beams between the lowest and the highest ring (within tolerance)

    @property
    def score(self) -> float:
        """2 found / (beams + rings): 1 when every beam has its ring and no ring is left over."""
        return 2 * self.found / (self.beams + self.found + self.extra)

    @property
    def fits(self) -> bool:
        """Few rings left over, and a ring for nearly every beam the rings span: beams above or below them may
        see nothing (an open sky, the vehicle's roof), those between them do."""
        return (self.extra <= max(1, EXTRA * (self.found + self.extra)) and self.found >= SPANNED * self.spanned
                and self.found >= FOUND * self.beams)  # fmt: skip

    def to_json(self) -> dict:
        return {"name": self.name, "beams": self.beams, "found": self.found, "extra": self.extra,
                "spanned": self.spanned, "rms_deg": round(self.rms_deg, 3) if self.found else None,
                "score": round(self.score, 3),
                "fits": self.fits}  # fmt: skip


def _elevations_deg(points: np.ndarray, offset_m: float) -> np.ndarray:
    return np.degrees(np.arctan2(points[:, 2] - offset_m, np.hypot(points[:, 0], points[:, 1])))


def _histogram(elevations_deg: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    edges = np.arange(-90.0, 90.0 + BIN_DEG, BIN_DEG)
    counts, _ = np.histogram(elevations_deg, edges)
    return counts.astype(np.float64), edges[:-1] + BIN_DEG / 2


def detect_layout(scans: Iterable[np.ndarray], *, min_range_m: float = MIN_RANGE_M) -> BeamLayout:
    """The rings of the scans (each (N, >=3) points in its own sensor frame; a few scans are plenty)."""
    from scipy.ndimage import gaussian_filter1d
    from scipy.signal import find_peaks

    pts = [np.asarray(p, np.float64)[:, :3] for p in scans]
    p = np.concatenate(pts) if pts else np.zeros((0, 3))
    p = p[np.isfinite(p).all(1) & (np.linalg.norm(p, axis=1) >= min_range_m)]
    if len(p) < 100:
        return BeamLayout(np.zeros(0), 0.0, len(p))
    offsets = np.round(np.arange(-MAX_OFFSET_M, MAX_OFFSET_M + 1e-9, 0.005), 3)
    sharpness = [float((_histogram(_elevations_deg(p, h))[0] ** 2).sum()) for h in offsets]
    h = float(offsets[int(np.argmax(sharpness))])
    counts, centres = _histogram(_elevations_deg(p, h))
    smooth = gaussian_filter1d(counts, 1.5)
    peaks, _ = find_peaks(smooth, distance=int(MIN_GAP_DEG / BIN_DEG), prominence=max(3.0, 5e-4 * len(p)))
    # each ring's elevation: the mean of the points within a few bins of its peak
    el = np.array([np.average(centres[k - 3 : k + 4], weights=counts[k - 3 : k + 4] + 1e-9) for k in peaks])
    return BeamLayout(el, h, len(p))


def _tolerances(beams_deg: np.ndarray) -> np.ndarray:
    gaps = np.diff(beams_deg)
    local = np.minimum(np.r_[gaps[:1], gaps], np.r_[gaps, gaps[-1:]])  # to the nearer neighbour
    return np.clip(SPACING_SHARE * local, MIN_TOLERANCE_DEG, TOLERANCE_DEG)


def preset_fit(layout: BeamLayout, sensor: SensorModel) -> PresetFit:
    """The rings matched to the sensor's beams in order (lowest to highest, a ring within tolerance of its
    beam): the most matches, then the least squared distance. In order, because one unit's beams may drift
    from the data sheet's by more than their spacing at the ends while keeping their order."""
    rings, beams = layout.elevations_deg, np.degrees(sensor.elevations())
    tol = _tolerances(beams)
    n, m = len(rings), len(beams)
    # count[i, j], sse[i, j]: the best matching of the first i rings to the first j beams
    count, sse = np.zeros((n + 1, m + 1), int), np.zeros((n + 1, m + 1))
    for i in range(1, n + 1):
        for j in range(1, m + 1):
            options = [(count[i - 1, j], -sse[i - 1, j]), (count[i, j - 1], -sse[i, j - 1])]
            d = abs(rings[i - 1] - beams[j - 1])
            if d <= tol[j - 1]:
                options.append((count[i - 1, j - 1] + 1, -(sse[i - 1, j - 1] + d * d)))
            c, e = max(options)
            count[i, j], sse[i, j] = c, -e
    found = int(count[n, m])
    rms = float(np.sqrt(sse[n, m] / found)) if found else float("nan")
    spanned = int(((beams >= rings.min() - tol) & (beams <= rings.max() + tol)).sum()) if n else 0
    return PresetFit(sensor.name, m, found, n - found, rms, spanned)


def ranked_fits(layout: BeamLayout, sensors: Sequence[SensorModel] | None = None) -> list[PresetFit]:
    """Every preset (or the given sensors) fitted to the layout, best first: those that fit, by beams matched,
    then the others by score; ties by rms."""
    fits = [preset_fit(layout, s) for s in (sensors if sensors is not None else SENSORS.values())]
    return sorted(fits, key=lambda f: (not f.fits, -f.found if f.fits else -f.score, f.rms_deg if f.found else np.inf))


def sensor_warning(layout: BeamLayout, sensor: SensorModel) -> str | None:
    """None when ``sensor`` fits the rings found; otherwise one line saying what was found and what fits."""
    if layout.beams == 0:
        return (f"no beam rings found in the scans ({layout.n_points} points beyond {MIN_RANGE_M:g} m): cannot "
                f"check that they are {sensor.name} scans in their own sensor frame")  # fmt: skip
    chosen = preset_fit(layout, sensor)
    if chosen.fits:
        return None
    found = (f"{layout.beams} beam rings found ({layout.elevations_deg[0]:.1f} to {layout.elevations_deg[-1]:.1f} "
             f"deg) do not fit {sensor.name} ({sensor.beams} beams, {chosen.found} matched)")  # fmt: skip
    best = ranked_fits(layout)[0]
    if best.fits and best.name != sensor.name:
        return f"{found}: the scans look like {best.name} (--sensor {best.name})"
    return f"{found}: no preset fits; describe the sensor in a sensor file (--sensor SENSOR.yaml)"


def spread_indices(n: int, k: int) -> list[int]:
    """At most ``k`` indices spread evenly over ``range(n)`` (the scans a check reads)."""
    return sorted({int(i) for i in np.linspace(0, n - 1, min(n, k)).round()}) if n else []


def layout_check(layout: BeamLayout, sensor: SensorModel) -> dict:
    """What a scene keeps of the check (scene.yaml meta "beam_layout"): the rings, the sensor's fit, the
    preset that fits best, and the warning (None when the sensor fits)."""
    return {**layout.to_json(), "sensor_fit": preset_fit(layout, sensor).to_json(),
            "best_preset": ranked_fits(layout)[0].to_json() if layout.beams else None,
            "warning": sensor_warning(layout, sensor)}  # fmt: skip
