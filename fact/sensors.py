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
    # Laser blocks, lowest first, when the beams are not evenly spaced: (beams, lowest, highest elevation in
    # rad), each block evenly spaced. None: one even block from elevation_min_rad to elevation_max_rad.
    blocks: tuple[tuple[int, float, float], ...] | None = None

    def __post_init__(self) -> None:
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
        if self.blocks is None:
            return np.linspace(self.elevation_min_rad, self.elevation_max_rad, self.beams)
        return np.concatenate([np.linspace(lo, hi, n) for n, lo, hi in self.blocks])

    def to_dict(self) -> dict:
        def plain(v):
            if isinstance(v, (tuple, list)):
                return [plain(x) for x in v]
            return v if isinstance(v, str) or v is None else float(v) if isinstance(v, float) else int(v)

        d = {k: plain(v) for k, v in asdict(self).items()}
        if d["blocks"] is None:
            del d["blocks"]  # scene.yaml of an evenly spaced sensor reads as before
        d["vertical_resolution_rad"] = float(self.vertical_resolution_rad)
        return d

    @classmethod
    def from_dict(cls, d: dict) -> SensorModel:
        keys = cls.__dataclass_fields__.keys()
        kw = {k: v for k, v in d.items() if k in keys}
        if kw.get("blocks") is not None:
            kw["blocks"] = tuple((int(n), float(lo), float(hi)) for n, lo, hi in kw["blocks"])
        return cls(**kw)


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
# Ouster OS1-128 (1024 x 10 Hz mode): 128 evenly spaced beams over ~43-45 deg; the span is that of the
# unit in scenes/real/os128_street (its metadata's beam altitudes, -21.82 to +20.95 deg).
OS1_128 = SensorModel(
    name="os128",
    beams=128,
    elevation_min_rad=float(np.deg2rad(-21.82)),
    elevation_max_rad=float(np.deg2rad(20.95)),
    azimuth_steps=1024,
    rate_hz=10.0,
    max_range_m=120.0,
)
SENSORS: dict[str, SensorModel] = {s.name: s for s in (HDL32E, HDL64E, OS1_128)}


def get_sensor(name: str) -> SensorModel:
    """Sensor preset by name ('hdl32', 'hdl64' or 'os128')."""
    try:
        return SENSORS[name.lower()]
    except KeyError:
        raise FactError(f"unknown sensor {name!r}; choose one of {sorted(SENSORS)}") from None
