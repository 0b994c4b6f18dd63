"""Spinning-lidar sensor models: the one definition shared by the scene model, simulator and features."""

from __future__ import annotations

from dataclasses import asdict, dataclass
from functools import cache
from pathlib import Path

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict, Field, model_validator

from fact.errors import FactError
from fact.yamlfile import first_error, read_mapping

MAX_BEAMS, MAX_AZIMUTH_STEPS = 1024, 100_000  # far above any lidar's; a file's larger count is an error, not memory


@dataclass(frozen=True)
class SensorModel:
    """A spinning lidar: beam elevations, azimuth sampling, range limits and noise."""

    __pydantic_config__ = ConfigDict(allow_inf_nan=False)  # from_dict: NaN and inf are refused

    name: str
    beams: int
    elevation_min_rad: float
    elevation_max_rad: float
    azimuth_steps: int = 1080
    rate_hz: float = 10.0
    max_range_m: float = 100.0
    min_range_m: float = 1.5
    range_noise_m: float = 0.015
    # Laser blocks, lowest first, when the beams are not evenly spaced: (beams, lowest, highest elevation in
    # rad), each block evenly spaced. None: one even block from elevation_min_rad to elevation_max_rad.
    blocks: tuple[tuple[int, float, float], ...] | None = None
    # Every beam's elevation (rad, lowest first) where the spacing follows no blocks (VLP-32C, Pandar64).
    beam_elevations_rad: tuple[float, ...] | None = None

    def __post_init__(self) -> None:
        bad = [
            (not 2 <= self.beams <= MAX_BEAMS, f"needs 2 to {MAX_BEAMS} beams, not {self.beams}"),
            (not self.elevation_min_rad < self.elevation_max_rad, "the lowest beam must be below the highest"),
            (not 0 <= self.min_range_m < self.max_range_m, "needs 0 <= min_range_m < max_range_m"),
            (not self.rate_hz > 0, "rate_hz must be positive"),
            (not 1 <= self.azimuth_steps <= MAX_AZIMUTH_STEPS, f"azimuth_steps must be 1 to {MAX_AZIMUTH_STEPS}"),
            (self.blocks is not None and self.beam_elevations_rad is not None, "give blocks or beam elevations, not both"),
        ]  # fmt: skip
        if msg := next((m for b, m in bad if b), None):
            raise FactError(f"sensor {self.name}: {msg}")
        if self.beam_elevations_rad is not None:
            el = np.asarray(self.beam_elevations_rad)
            if len(el) != self.beams:
                raise FactError(f"sensor {self.name}: {len(el)} beam elevations for {self.beams} beams")
            if not (np.diff(el) > 0).all():
                raise FactError(f"sensor {self.name}: beam elevations must be distinct, lowest first")
            if not np.allclose((el[0], el[-1]), (self.elevation_min_rad, self.elevation_max_rad), rtol=0, atol=1e-9):
                raise FactError(f"sensor {self.name}: beam elevations do not span elevation_min_rad..elevation_max_rad")
        if self.blocks is not None:
            held = sum(n for n, _, _ in self.blocks)
            if held != self.beams:
                raise FactError(f"sensor {self.name}: blocks hold {held} beams, not {self.beams}")
            span = (self.blocks[0][1], self.blocks[-1][2])
            if not np.allclose(span, (self.elevation_min_rad, self.elevation_max_rad), rtol=0, atol=1e-9):
                raise FactError(f"sensor {self.name}: blocks do not span elevation_min_rad..elevation_max_rad")

    @property
    def vertical_resolution_rad(self) -> float:
        """Mean angle between adjacent beams (the paper's alpha)."""
        return (self.elevation_max_rad - self.elevation_min_rad) / (self.beams - 1)

    def elevations(self) -> np.ndarray:
        """Beam elevations in radians, lowest first."""
        if self.beam_elevations_rad is not None:
            return np.asarray(self.beam_elevations_rad, np.float64)
        if self.blocks is None:
            return np.linspace(self.elevation_min_rad, self.elevation_max_rad, self.beams)
        return np.concatenate([np.linspace(lo, hi, n) for n, lo, hi in self.blocks])

    def to_dict(self) -> dict:
        def plain(v):
            if isinstance(v, (tuple, list)):
                return [plain(x) for x in v]
            return v if isinstance(v, str) or v is None else float(v) if isinstance(v, float) else int(v)

        d = {k: plain(v) for k, v in asdict(self).items()}
        for key in ("blocks", "beam_elevations_rad"):
            if d[key] is None:
                del d[key]  # scene.yaml of an evenly spaced sensor reads as before
        d["vertical_resolution_rad"] = float(self.vertical_resolution_rad)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> SensorModel:
        """Inverse of to_dict (other keys ignored); FactError when a value is missing or of the wrong type."""
        try:
            return _sensor_adapter().validate_python(d)
        except pydantic.ValidationError as exc:
            raise FactError(f"invalid sensor model: {first_error(exc)}") from None


@cache
def _sensor_adapter() -> pydantic.TypeAdapter:
    """Validates a sensor dict against SensorModel's field types: finite numbers, lists taken as tuples."""
    return pydantic.TypeAdapter(SensorModel)


def even(name: str, beams: int, lowest_deg: float, highest_deg: float, **kw) -> SensorModel:
    """A sensor whose beams are evenly spaced from ``lowest_deg`` to ``highest_deg``."""
    return SensorModel(name, beams, float(np.deg2rad(lowest_deg)), float(np.deg2rad(highest_deg)), **kw)


def listed(name: str, elevations_deg: list[float], **kw) -> SensorModel:
    """A sensor of the listed beam elevations (degrees, any order)."""
    el = np.deg2rad(np.sort(np.asarray(elevations_deg, np.float64)))
    return SensorModel(name, len(el), float(el[0]), float(el[-1]), beam_elevations_rad=tuple(map(float, el)), **kw)


HDL32E = SensorModel(
    name="hdl32",
    beams=32,
    elevation_min_rad=float(np.deg2rad(-30.67)),
    elevation_max_rad=float(np.deg2rad(10.67)),
    azimuth_steps=1080,
    rate_hz=20.0,
    max_range_m=70.0,
)
# The HDL-64E (KITTI's) has two blocks of 32 lasers: the lower one every ~1/2 deg, the upper one every ~1/3 deg.
HDL64E = SensorModel(
    name="hdl64",
    beams=64,
    elevation_min_rad=float(np.deg2rad(-24.8)),
    elevation_max_rad=float(np.deg2rad(2.0)),
    blocks=(
        (32, float(np.deg2rad(-24.8)), float(np.deg2rad(-8.83))),
        (32, float(np.deg2rad(-8.33)), float(np.deg2rad(2.0))),
    ),
    azimuth_steps=2000,
    rate_hz=10.0,
    max_range_m=120.0,
)
# Ouster OS1-128 (1024 x 10 Hz mode), -21.82 to +20.95 deg: the beam altitudes of the unit in
# scenes/real/os128_street (its metadata, OS-1-128_v2.3.0_1024x10.json in the ouster-sdk tests), not quite even
# (0.28 to 0.37 deg apart). Scenes written before keep their own, evenly spaced, model in scene.yaml.
OS1_128 = listed(
    "os128",
    [20.95, 20.67, 20.36, 20.03, 19.73, 19.41, 19.11, 18.76, 18.47, 18.14, 17.82, 17.5, 17.19, 16.86, 16.53, 16.2,
     15.89, 15.56, 15.23, 14.9, 14.57, 14.23, 13.9, 13.57, 13.25, 12.91, 12.57, 12.22, 11.9, 11.55, 11.2, 10.87,
     10.54, 10.18, 9.84, 9.51, 9.15, 8.81, 8.47, 8.11, 7.78, 7.43, 7.08, 6.74, 6.39, 6.04, 5.7, 5.34, 4.98, 4.64,
     4.29, 3.93, 3.58, 3.24, 2.88, 2.53, 2.17, 1.82, 1.47, 1.12, 0.78, 0.41, 0.07, -0.28, -0.64, -0.99, -1.35,
     -1.7, -2.07, -2.4, -2.75, -3.11, -3.46, -3.81, -4.15, -4.5, -4.86, -5.22, -5.57, -5.9, -6.27, -6.61, -6.97,
     -7.3, -7.67, -8.01, -8.35, -8.69, -9.05, -9.38, -9.71, -10.07, -10.42, -10.76, -11.09, -11.43, -11.78,
     -12.12, -12.46, -12.78, -13.15, -13.46, -13.8, -14.12, -14.48, -14.79, -15.11, -15.46, -15.79, -16.12,
     -16.45, -16.76, -17.11, -17.44, -17.74, -18.06, -18.39, -18.72, -19.02, -19.32, -19.67, -19.99, -20.27,
     -20.57, -20.92, -21.22, -21.54, -21.82],
    azimuth_steps=1024, rate_hz=10.0, max_range_m=120.0,
)  # fmt: skip

# Presets from the makers' data sheets and user manuals (beam elevations, maximum range, default rate and
# columns). min_range_m stays 1.5 m for every car-mounted preset: it drops the vehicle's own returns, and it is
# above every data sheet's minimum range.
# Velodyne VLP-16 (Puck) data sheet: 16 channels, -15 to +15 deg every 2 deg, 100 m, 10 Hz at 0.2 deg.
VLP16 = even("vlp16", 16, -15.0, 15.0, azimuth_steps=1800, rate_hz=10.0, max_range_m=100.0)
# Velodyne VLP-32C (Ultra Puck) data sheet and manual: 32 channels, -25 to +15 deg, densest (1/3 deg) near the
# horizon, 200 m, 10 Hz at 0.2 deg.
VLP32C = listed(
    "vlp32c",
    [-25.0, -15.639, -11.31, -8.843, -7.254, -6.148, -5.333, -4.667, -4.0, -3.667, -3.333, -3.0, -2.667, -2.333,
     -2.0, -1.667, -1.333, -1.0, -0.667, -0.333, 0.0, 0.333, 0.667, 1.0, 1.333, 1.667, 2.333, 3.333, 4.667, 7.0,
     10.333, 15.0],
    azimuth_steps=1800, rate_hz=10.0, max_range_m=200.0,
)  # fmt: skip
# Ouster OS0 / OS1 / OS2, Rev 6 data sheets: evenly spaced beams (the default uniform beam configuration) over
# 90 / 42.4 / 22.5 deg centred on the horizon; 50 / 120 / 240 m; 1024 columns at 10 Hz.
OS0_64 = even("os0-64", 64, -45.0, 45.0, azimuth_steps=1024, rate_hz=10.0, max_range_m=50.0)
OS1_32 = even("os1-32", 32, -21.2, 21.2, azimuth_steps=1024, rate_hz=10.0, max_range_m=120.0)
OS1_64 = even("os1-64", 64, -21.2, 21.2, azimuth_steps=1024, rate_hz=10.0, max_range_m=120.0)
OS2_64 = even("os2-64", 64, -11.25, 11.25, azimuth_steps=1024, rate_hz=10.0, max_range_m=240.0)
# Hesai Pandar64 user manual (its angle correction table): 64 channels, -25 to +15 deg, every 0.167 deg from
# -6 to +2 deg; 200 m, 10 Hz at 0.2 deg.
PANDAR64 = listed(
    "pandar64",
    [14.882, 11.032, 8.059, 5.057, 3.04, 2.028, 1.86, 1.688, 1.522, 1.351, 1.184, 1.013, 0.846, 0.675, 0.508,
     0.337, 0.169, 0.0, -0.169, -0.337, -0.508, -0.675, -0.845, -1.013, -1.184, -1.351, -1.522, -1.688, -1.86,
     -2.028, -2.198, -2.365, -2.536, -2.7, -2.873, -3.04, -3.21, -3.375, -3.548, -3.712, -3.884, -4.05, -4.221,
     -4.385, -4.558, -4.72, -4.892, -5.057, -5.229, -5.391, -5.565, -5.726, -5.898, -6.061, -7.063, -8.059,
     -9.06, -9.885, -11.032, -12.006, -12.974, -13.93, -18.889, -24.897],
    azimuth_steps=1800, rate_hz=10.0, max_range_m=200.0,
)  # fmt: skip
# Hesai PandarXT-32 user manual: 32 channels, -16 to +15 deg every 1 deg, 120 m, 10 Hz at 0.18 deg.
XT32 = even("xt32", 32, -16.0, 15.0, azimuth_steps=2000, rate_hz=10.0, max_range_m=120.0)

SENSORS: dict[str, SensorModel] = {
    s.name: s for s in (HDL32E, HDL64E, OS1_128, VLP16, VLP32C, OS0_64, OS1_32, OS1_64, OS2_64, PANDAR64, XT32)
}


def get_sensor(name: str) -> SensorModel:
    """A sensor preset by name (SENSORS), or a sensor file (``*.yaml``, read_sensor_file)."""
    if str(name).lower().endswith((".yaml", ".yml")):
        return read_sensor_file(name)
    try:
        return SENSORS[name.lower()]
    except KeyError:
        raise FactError(f"unknown sensor {name!r}; choose one of {', '.join(SENSORS)} or give a sensor file "
                        "(SENSOR.yaml, docs/FORMATS.md)") from None  # fmt: skip


class SensorFile(BaseModel):
    """A sensor file (`--sensor SENSOR.yaml`, docs/FORMATS.md) for a spinning lidar that has no preset:

    name: roof-vlp16          # optional (default: the file's name)
    beams: 16                 # evenly spaced over fov_deg ...
    fov_deg: [-15, 15]        # lowest and highest beam elevation
    elevations_deg: [...]     # ... or every beam's elevation instead of beams + fov_deg
    max_range_m: 100
    rate_hz: 10
    min_range_m: 1.5          # optional: returns closer than this are dropped (the vehicle's own)
    azimuth_steps: 1800       # optional: columns per sweep
    range_noise_m: 0.015      # optional: the simulator's range noise
    """

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)

    name: str
    beams: int | None = Field(None, ge=2)
    fov_deg: tuple[float, float] | None = None
    elevations_deg: list[float] | None = Field(None, min_length=2)
    max_range_m: float = Field(gt=0)
    rate_hz: float = Field(gt=0)
    min_range_m: float = Field(1.5, ge=0)
    azimuth_steps: int = Field(1024, ge=1)
    range_noise_m: float = Field(0.015, ge=0)

    @model_validator(mode="after")
    def _one_layout(self):
        if self.elevations_deg is not None and (self.beams is not None or self.fov_deg is not None):
            raise ValueError("give elevations_deg, or beams and fov_deg, not both")
        if self.elevations_deg is None and (self.beams is None or self.fov_deg is None):
            raise ValueError("give the beam layout: beams and fov_deg, or elevations_deg")
        if self.fov_deg is not None and not -90 <= self.fov_deg[0] < self.fov_deg[1] <= 90:
            raise ValueError("fov_deg must be [lowest, highest] elevation, -90 to 90 degrees")
        if self.elevations_deg is not None:
            if not all(-90 <= e <= 90 for e in self.elevations_deg):
                raise ValueError("elevations_deg must lie between -90 and 90 degrees")
            if len(set(self.elevations_deg)) != len(self.elevations_deg):
                raise ValueError("elevations_deg holds a beam twice")
        return self

    def sensor(self) -> SensorModel:
        kw = {"min_range_m": self.min_range_m, "max_range_m": self.max_range_m, "rate_hz": self.rate_hz,
              "azimuth_steps": self.azimuth_steps, "range_noise_m": self.range_noise_m}  # fmt: skip
        if self.elevations_deg is not None:
            return listed(self.name, self.elevations_deg, **kw)
        return even(self.name, self.beams, *self.fov_deg, **kw)


def read_sensor_file(path: str | Path) -> SensorModel:
    """The sensor model of a sensor file; FactError in one line naming the file on any problem."""
    path = Path(path)
    data = read_mapping(path, "sensor file")
    data.setdefault("name", path.stem)
    try:
        return SensorFile.model_validate(data).sensor()
    except pydantic.ValidationError as exc:
        raise FactError(f"invalid sensor file: {first_error(exc)}", path) from None
    except FactError as exc:  # the sensor model's own checks (e.g. min_range_m above max_range_m)
        raise FactError(f"invalid sensor file: {exc}", path) from None
