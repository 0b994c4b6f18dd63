"""Scene recipes: the YAML that says which world to build, which sensor drives it how, and how to register.

Example (see scenes/*.yaml)::

    name: tiny
    seed: 0
    sensor: hdl32
    world: {style: urban, seed: 0, length_m: 200}
    drive: {speed_mps: 8, n_scans: 8, scan_every: 4}
    registration: {method: gicp, loop_radius_m: 8, loop_min_gap: 30}
    vehicle: {max_yaw_rate: 1.5}     # optional: the car's limits, for the kinematic check (scene.meta)
    speedometer: {scale_sd: 0.01}    # optional: the simulated speed source (null: the scene has no speeds)
    actors: {vehicles_per_km: 10, pedestrians_per_km: 30}   # optional: moving actors (default none)

The ``get_*`` factories turn a recipe into plain calls: ``get_world(r)``, ``get_lidar(r, world)``, ``get_poses(r, world)``,
``get_drive(r, world)`` (poses and true speeds).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Literal

import numpy as np
import pydantic
from pydantic import BaseModel, ConfigDict, Field, model_validator

from fact.errors import FactError
from fact.io.kitti_poses import read_kitti_poses
from fact.io.tum import read_tum
from fact.mapping.evidence import VehicleLimits
from fact.sensors import SENSORS, get_sensor
from fact.sim.drive import DriveLimits, drive_states, poses_from_trajectory
from fact.sim.lidar import Lidar, LidarEffects
from fact.sim.worlds import World, build_world, style_params
from fact.yamlfile import first_error, read_mapping

SPEED_JITTER = 0.05


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class WorldSpec(_Strict):
    """Which world: style, seed, route length and style parameters (see fact.sim.dressing)."""

    style: Literal["urban", "suburban", "highway", "carpark", "corridor", "mixed"]
    seed: int = 0
    length_m: float = Field(1000.0, gt=0)
    params: dict[str, Any] = Field(default_factory=dict)

    @model_validator(mode="after")
    def _known_params(self) -> WorldSpec:
        try:
            style_params(self.style, self.params)
        except FactError as exc:
            raise ValueError(str(exc)) from None
        return self

    def kwargs(self) -> dict[str, Any]:
        """Keyword arguments of build_world (``build_world(**spec)`` works too)."""
        return {"style": self.style, "seed": self.seed, "length_m": self.length_m, **self.params}

    def keys(self):
        return self.kwargs().keys()

    def __getitem__(self, key: str) -> Any:
        return self.kwargs()[key]


class DriveSpec(_Strict):
    """How the sensor drives the world's path; every scan_every-th sensor frame becomes a scan."""

    speed_mps: float = Field(10.0, gt=0, le=40)
    n_scans: int = Field(ge=2)
    scan_every: int = Field(1, ge=1)
    start_m: float = Field(0.0, ge=0)
    sensor_height_m: float = Field(1.8, gt=0, le=5)
    wander_m: float = Field(0.3, ge=0, le=2)
    # How the driver takes the road (fact.sim.drive.DriveLimits: a road car driven calmly): corners cut to
    # the minimum turning radius (m), speed through curves within the yaw rate (rad/s) and lateral
    # acceleration (m/s^2), speeding up within max_acc and slowing down within max_brake (m/s^2).
    min_turn_radius_m: float = Field(DriveLimits.min_turn_radius, ge=3, le=100)
    max_yaw_rate: float = Field(DriveLimits.max_yaw_rate, gt=0, le=2)
    max_lateral_acc: float = Field(DriveLimits.max_lateral_acc, gt=0, le=10)
    max_acc: float = Field(DriveLimits.max_acc, gt=0, le=10)
    max_brake: float = Field(DriveLimits.max_brake, gt=0, le=10)
    # Instead of driving the world's path: a KITTI or TUM trajectory file (T_world_sensor, z up; relative
    # paths are taken from the recipe's folder), put on the world's ground; n_scans caps its length.
    trajectory: Path | None = None
    trajectory_format: Literal["kitti", "tum"] = "kitti"

    def limits(self) -> DriveLimits:
        """The driver's limits as the drive takes them."""
        return DriveLimits(
            self.min_turn_radius_m, self.max_yaw_rate, self.max_lateral_acc, self.max_acc, self.max_brake
        )


class RegistrationSpec(_Strict):
    """How the simulated scans are registered into estimated poses and a pose graph."""

    # perturbed: no registration; every edge is the ground truth with an error of a uniformly drawn class
    # (fact.mapping.injected.perturbed_graph), an evaluation set with errors of every class.
    method: Literal["icp_p2l", "gicp", "perturbed"] = "gicp"
    loop_radius_m: float = Field(8.0, ge=0)  # 0: no loop closures
    loop_min_gap: int = Field(30, ge=1)  # scan-index gap between the two ends of a loop edge
    # Loop candidates come from the estimated poses, never the ground truth; place recognition (Scan Context,
    # fact.mapping.place) confirms them and finds the revisits that drift hides. Perturbed graphs: unused.
    place_recognition: bool = True
    # with lidar.sweep_motion: the odometry deskews the raw sweeps and the scene keeps them so (perturbed graphs
    # too: GICP odometry estimates the motion that deskews them, its poses are not kept)
    deskew: bool = True


_CAR = VehicleLimits()


class VehicleSpec(_Strict):
    """The car's limits (fact.mapping.evidence.VehicleLimits, same names and defaults): written to the scene's
    meta["vehicle"] so that the kinematic check judges the scene's edges by them; the drive stays inside."""

    max_speed: float = Field(_CAR.max_speed, gt=0)  # m/s
    max_acceleration: float = Field(_CAR.max_acceleration, gt=0)  # m/s^2, speeding up or braking
    max_yaw_rate: float = Field(_CAR.max_yaw_rate, gt=0)  # rad/s
    max_lateral_acceleration: float = Field(_CAR.max_lateral_acceleration, gt=0)  # m/s^2
    odometry_noise_m: float = Field(_CAR.odometry_noise_m, gt=0)  # a good registration's error, tolerated

    def limits(self) -> VehicleLimits:
        return VehicleLimits.from_dict(self.model_dump())


class ActorsSpec(_Strict):
    """Moving actors (fact.sim.actors): oncoming vehicles and pedestrians per km of the world's path."""

    vehicles_per_km: float = Field(0.0, ge=0, le=200)
    pedestrians_per_km: float = Field(0.0, ge=0, le=500)


class SpeedometerSpec(_Strict):
    """The vehicle's speed source beside the lidar (wheel odometry): the true speed of the sensor at each scan,
    scaled by one error drawn per drive (an uncalibrated tyre radius) plus white noise (Scene.speeds)."""

    scale_sd: float = Field(0.01, ge=0, le=0.1)  # standard deviation of the scale error
    noise_mps: float = Field(0.05, ge=0, le=1)  # of the noise

    def measure(self, true_speeds: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        scale = 1.0 + self.scale_sd * rng.standard_normal()
        return np.maximum(true_speeds * scale + self.noise_mps * rng.standard_normal(len(true_speeds)), 0.0)


class Recipe(_Strict):
    """A scene recipe: world, sensor, drive and registration, with one seed for the lidar and drive."""

    name: str
    seed: int = 0
    sensor: Literal[tuple(SENSORS)] = "hdl32"  # any sensor preset
    world: WorldSpec
    drive: DriveSpec
    registration: RegistrationSpec = Field(default_factory=RegistrationSpec)
    lidar: dict[str, Any] = Field(default_factory=dict)  # LidarEffects overrides, e.g. {random_drop: 0.1}
    vehicle: VehicleSpec = Field(default_factory=VehicleSpec)
    speedometer: SpeedometerSpec | None = Field(default_factory=SpeedometerSpec)
    actors: ActorsSpec = Field(default_factory=ActorsSpec)

    @model_validator(mode="after")
    def _drive_fits(self) -> Recipe:
        d, rate, car = self.drive, get_sensor(self.sensor).rate_hz, self.vehicle
        if d.trajectory is not None:
            return self
        for what, drive, limit in (
            ("speed_mps (with its jitter)", d.speed_mps * (1 + SPEED_JITTER), car.max_speed),
            ("max_acc", d.max_acc, car.max_acceleration),
            ("max_brake", d.max_brake, car.max_acceleration),
            ("max_yaw_rate", d.max_yaw_rate, car.max_yaw_rate),
            ("max_lateral_acc", d.max_lateral_acc, car.max_lateral_acceleration),
        ):
            if drive > limit:
                raise ValueError(f"drive.{what} {drive:g} is above the vehicle's limit {limit:g}")
        need = d.start_m + (d.n_scans - 1) * d.scan_every * d.speed_mps / rate * (1 + SPEED_JITTER)
        if need > self.world.length_m:
            raise ValueError(f"drive needs ~{need:.0f} m of path but world.length_m is {self.world.length_m:.0f}")
        self.effects()
        return self

    def effects(self) -> LidarEffects:
        """The lidar effects: defaults with the recipe's overrides."""
        known = LidarEffects.__dataclass_fields__
        unknown = sorted(set(self.lidar) - set(known))
        if unknown:
            raise ValueError(f"unknown lidar effect {unknown[0]!r}; known: {', '.join(known)}")
        try:
            return pydantic.TypeAdapter(LidarEffects).validate_python(self.lidar)
        except pydantic.ValidationError as exc:
            err = exc.errors()[0]
            raise ValueError(f"lidar.{'.'.join(map(str, err['loc']))}: {err['msg']}") from None


def load_recipe(path: str | Path) -> Recipe:
    """Read and validate a recipe YAML; FactError with one line naming the file on any problem."""
    path = Path(path)
    data = read_mapping(path, "recipe")
    data.setdefault("name", path.stem)
    drive = data.get("drive")
    if isinstance(drive, dict) and isinstance(drive.get("trajectory"), str) and drive["trajectory"]:
        drive["trajectory"] = str(path.parent / drive["trajectory"])  # other values: the validation's error
    try:
        return Recipe.model_validate(data)
    except pydantic.ValidationError as exc:
        raise FactError(f"invalid recipe: {first_error(exc)}", path) from None


def get_world(recipe: Recipe) -> World:
    """The recipe's world."""
    return build_world(**recipe.world)


def get_lidar(recipe: Recipe, world: World) -> Lidar:
    """The recipe's lidar in a world (holds the ray-casting scene: build once, scan many)."""
    return Lidar(world, get_sensor(recipe.sensor), effects=recipe.effects(), seed=recipe.seed)


def get_poses(recipe: Recipe, world: World) -> np.ndarray:
    """Ground-truth (N,4,4) T_world_sensor of the recipe's drive."""
    return get_drive(recipe, world)[0]


def get_drive(recipe: Recipe, world: World) -> tuple[np.ndarray, np.ndarray | None]:
    """Ground-truth (N,4,4) T_world_sensor of the recipe's drive and its true speeds (N,), m/s (None for a
    replayed trajectory file, which has only poses)."""
    d = recipe.drive
    if d.trajectory is not None:
        if d.trajectory_format == "kitti":
            traj = read_kitti_poses(d.trajectory)
        else:
            traj = read_tum(d.trajectory)[1]
        return poses_from_trajectory(traj[: d.n_scans], world=world, sensor_height=d.sensor_height_m), None
    return drive_states(
        world,
        get_sensor(recipe.sensor),
        speed_mps=d.speed_mps,
        n_scans=d.n_scans,
        every=d.scan_every,
        start_m=d.start_m,
        seed=recipe.seed,
        sensor_height=d.sensor_height_m,
        wander_m=d.wander_m,
        speed_jitter=SPEED_JITTER,
        limits=d.limits(),
    )


def scan_rng(recipe: Recipe) -> np.random.Generator:
    """The random generator for the recipe's scans (noise and drops), in scan order."""
    return np.random.default_rng([recipe.seed, 3])
