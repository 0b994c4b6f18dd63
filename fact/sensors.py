"""Spinning-lidar sensor models: the one definition shared by the scene model, simulator and features."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

from fact.errors import FactError


@dataclass(frozen=True)
class SensorModel:
    """A spinning lidar: beam elevations, azimuth sampling, range limits and noise."""

    name: str
    beams: int
    elevation_min_rad: float
    elevation_max_rad: float
    azimuth_steps: int = 1080
    rate_hz: float = 10.0
    max_range_m: float = 100.0
    min_range_m: float = 1.5
    range_noise_m: float = 0.015

    @property
    def vertical_resolution_rad(self) -> float:
        """Angle between adjacent beams (uniform spacing)."""
        return (self.elevation_max_rad - self.elevation_min_rad) / (self.beams - 1)

    def elevations(self) -> np.ndarray:
        """Beam elevations in radians, lowest first."""
        return np.linspace(self.elevation_min_rad, self.elevation_max_rad, self.beams)

    def to_dict(self) -> dict:
        d = {
            k: (v if isinstance(v, str) else float(v) if isinstance(v, float) else int(v))
            for k, v in asdict(self).items()
        }
        d["vertical_resolution_rad"] = float(self.vertical_resolution_rad)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> SensorModel:
        keys = cls.__dataclass_fields__.keys()
        return cls(**{k: v for k, v in d.items() if k in keys})


HDL32E = SensorModel(
    name="hdl32",
    beams=32,
    elevation_min_rad=float(np.deg2rad(-30.67)),
    elevation_max_rad=float(np.deg2rad(10.67)),
    azimuth_steps=1080,
    rate_hz=20.0,
    max_range_m=70.0,
)
HDL64E = SensorModel(
    name="hdl64",
    beams=64,
    elevation_min_rad=float(np.deg2rad(-24.8)),
    elevation_max_rad=float(np.deg2rad(2.0)),
    azimuth_steps=2000,
    rate_hz=10.0,
    max_range_m=120.0,
)
SENSORS: dict[str, SensorModel] = {s.name: s for s in (HDL32E, HDL64E)}


def get_sensor(name: str) -> SensorModel:
    """Sensor preset by name ('hdl32' or 'hdl64')."""
    try:
        return SENSORS[name.lower()]
    except KeyError:
        raise FactError(f"unknown sensor {name!r}; choose one of {sorted(SENSORS)}") from None
