"""Spinning-lidar simulation: ray casting of a world mesh (open3d RaycastingScene) with sensor effects.

A scan is one revolution. Given the sensor's body twist over the sweep, each azimuth column fires from its own
pose (fact.mapping.deskew: times from the scan's reference, mid-sweep facing forward; the head spins clockwise
seen from above, from the back through the front to the back) and the points lie in the sensor frame of their
firing, as a real lidar's raw sweep; without one the revolution is instantaneous. Moving actors
(fact.sim.actors) are where they are at the scan's time. No multiple returns.
"""

from __future__ import annotations

import zlib
from dataclasses import dataclass

import numpy as np
import open3d as o3d
import trimesh

from fact.io.scene import Scan
from fact.mapping.deskew import firing_poses
from fact.sensors import SensorModel
from fact.sim.worlds import World


@dataclass(frozen=True)
class LidarEffects:
    """Sensor imperfections; ``LidarEffects.ideal()`` turns them all off."""

    range_noise: bool = True  # Gaussian along the ray, sigma = range_noise_m
    range_noise_m: float | None = None  # None: the sensor's own sigma (sensor.range_noise_m)
    beam_range_bias_m: float = 0.0  # std of a fixed per-beam range offset (a laser's residual distance calibration)
    footprint_rad: float = 1.0e-3  # beam divergence: extra noise 0.5 * div * r * tan(incidence) ...
    footprint_cap_m: float = 0.03  # ... capped here
    random_drop: float = 0.07  # drop probability of any return
    grazing_start_deg: float = 80.0  # grazing drop rises from 0 at this incidence ...
    grazing_max: float = 0.8  # ... quadratically to this probability at 90 deg
    weak_returns: bool = True  # detection probability from reflectivity, incidence and range
    elevation_jitter_rad: float = 3.0e-4  # std of a fixed per-beam calibration offset
    random_phase: bool = True  # each revolution starts at a random azimuth
    intensity_noise: float = 0.03
    sweep_motion: bool = False  # each firing from its own pose along the drive (raw sweeps, per-point times)

    @classmethod
    def ideal(cls) -> LidarEffects:
        """Exact ranges, no drops, nominal beams, fixed azimuths."""
        return cls(False, None, 0.0, 0.0, 0.0, 0.0, 80.0, 0.0, False, 0.0, False, 0.0, False)


class RayScene:
    """A world mesh in an open3d RaycastingScene, shifted to a local origin so float32 keeps mm precision."""

    def __init__(self, mesh: trimesh.Trimesh, reflectivity: np.ndarray | None = None):
        self.origin = np.round(np.asarray(mesh.bounds, dtype=np.float64).mean(0))
        v = (np.asarray(mesh.vertices, dtype=np.float64) - self.origin).astype(np.float32)
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(o3d.core.Tensor(v), o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)))
        n = len(mesh.faces)
        self.reflectivity = (
            np.full(n, 0.4, np.float32) if reflectivity is None else np.asarray(reflectivity, np.float32)
        )

    @classmethod
    def of(cls, world: World | trimesh.Trimesh | RayScene) -> RayScene:
        """The scene of a world or mesh (a RayScene passes through, so two sensors can share one)."""
        if isinstance(world, RayScene):
            return world
        if isinstance(world, World):
            return cls(world.mesh, world.reflectivity)
        return cls(world)

    def cast(self, origin: np.ndarray, directions: np.ndarray, nthreads: int = 0):
        """First hits of rays from one world point (3,) or one per ray (N,3): distance (inf if none), face index,
        unit face normal."""
        rays = np.empty((len(directions), 6), np.float32)
        rays[:, :3] = np.asarray(origin, dtype=np.float64) - self.origin
        rays[:, 3:] = directions
        out = self._scene.cast_rays(o3d.core.Tensor(rays), nthreads=nthreads)
        return out["t_hit"].numpy(), out["primitive_ids"].numpy(), out["primitive_normals"].numpy()


class Lidar:
    """A spinning lidar of a sensor model in one world: ``Lidar(world, sensor).scan(T_world_sensor, rng)``."""

    def __init__(
        self,
        world: World | trimesh.Trimesh | RayScene,
        sensor: SensorModel,
        *,
        effects: LidarEffects = LidarEffects(),
        seed: int = 0,
        nthreads: int = 0,
    ):
        self.scene, self.sensor, self.effects, self.nthreads = RayScene.of(world), sensor, effects, nthreads
        rng = np.random.default_rng([seed, zlib.crc32(sensor.name.encode())])
        self.elevations = sensor.elevations() + rng.normal(0.0, 1.0, sensor.beams) * effects.elevation_jitter_rad
        self.beam_gain = np.clip(1.0 + rng.normal(0.0, 0.08, sensor.beams) * (effects.intensity_noise > 0), 0.7, 1.3)
        self.beam_bias = rng.normal(0.0, 1.0, sensor.beams) * effects.beam_range_bias_m
        self._cos_el, self._sin_el = np.cos(self.elevations), np.sin(self.elevations)

    def directions(self, phase: float = 0.0) -> np.ndarray:
        """(azimuth_steps * beams, 3) unit ray directions in the sensor frame, azimuth-major."""
        az = phase + 2.0 * np.pi * np.arange(self.sensor.azimuth_steps) / self.sensor.azimuth_steps
        d = np.empty((len(az), self.sensor.beams, 3))
        d[..., 0] = np.cos(az)[:, None] * self._cos_el
        d[..., 1] = np.sin(az)[:, None] * self._cos_el
        d[..., 2] = self._sin_el
        return d.reshape(-1, 3)

    def firing_times(self, phase: float = 0.0) -> np.ndarray:
        """(azimuth_steps,) s from the reference time of each azimuth column of directions(phase): -T/2 at the
        back, 0 facing forward, +T/2 at the back again (the head spins clockwise: azimuth falls with time)."""
        az = phase + 2.0 * np.pi * np.arange(self.sensor.azimuth_steps) / self.sensor.azimuth_steps
        return -np.angle(np.exp(1j * az)) / (2.0 * np.pi * self.sensor.rate_hz)

    def scan(
        self,
        T_world_sensor: np.ndarray,
        rng: np.random.Generator,
        twist: np.ndarray | None = None,
        dynamic: RayScene | None = None,
    ) -> Scan:
        """One revolution from a pose: points (float32, sensor frame) and intensity in [0,1]. With the body
        ``twist`` over the sweep (rotation rate, velocity in the sensor frame), each column fires from its own
        pose, the points lie in its frame and the scan carries their times. ``dynamic``: what else is in the
        world at this scan's time (fact.sim.actors), hit where it is nearer than the static world."""
        fx, s = self.effects, self.sensor
        phase = rng.uniform(0.0, 2.0 * np.pi / s.azimuth_steps) if fx.random_phase else 0.0
        d = self.directions(phase)
        R, origin, times = T_world_sensor[:3, :3], T_world_sensor[:3, 3], None
        world_d = d @ R.T
        if twist is not None:
            times = np.repeat(self.firing_times(phase), s.beams)  # azimuth-major, as directions
            R_fire, t_fire = firing_poses(twist, self.firing_times(phase))
            R_fire, t_fire = np.repeat(R_fire, s.beams, axis=0), np.repeat(t_fire, s.beams, axis=0)
            origin = t_fire @ R.T + T_world_sensor[:3, 3]
            world_d = np.einsum("ij,njk,nk->ni", R, R_fire, d)
        t, prim, normal = self.scene.cast(origin, world_d.astype(np.float32), self.nthreads)
        refl = self.scene.reflectivity[np.where(np.isfinite(t), prim, 0)]
        if dynamic is not None:
            t2, prim2, normal2 = dynamic.cast(origin, world_d.astype(np.float32), self.nthreads)
            near = t2 < t
            t, normal = np.where(near, t2, t), np.where(near[:, None], normal2, normal)
            refl = np.where(near, dynamic.reflectivity[np.where(near, prim2, 0)], refl)
        hit = np.flatnonzero(np.isfinite(t) & (t <= s.max_range_m + 1.0))
        d, r, refl = d[hit], t[hit].astype(np.float64), refl[hit]
        cos_i = np.clip(np.abs((normal[hit] * world_d[hit]).sum(1)), 1e-3, 1.0)
        n = len(r)
        if fx.beam_range_bias_m:
            r = r + self.beam_bias[hit % s.beams]
        if fx.range_noise:
            sigma = np.hypot(
                s.range_noise_m if fx.range_noise_m is None else fx.range_noise_m,
                np.minimum(fx.footprint_cap_m, 0.5 * fx.footprint_rad * r * np.sqrt(1.0 / cos_i**2 - 1.0)),
            )
            r = r + rng.normal(0.0, 1.0, n) * sigma
        keep = (r >= s.min_range_m) & (r <= s.max_range_m) & (rng.random(n) >= fx.random_drop)
        if fx.grazing_max > 0:
            start = np.deg2rad(fx.grazing_start_deg)
            ramp = np.clip((np.arccos(cos_i) - start) / (np.pi / 2 - start), 0.0, 1.0)
            keep &= rng.random(n) >= fx.grazing_max * ramp**2
        if fx.weak_returns:
            # Returned power ~ reflectivity * sqrt(cos) / r^2 (rough surfaces), 50 % detected for a
            # 10 % target at max range, head on; a soft threshold in log power.
            power = refl * np.sqrt(cos_i) * (s.max_range_m / np.maximum(r, 1e-3)) ** 2 / 0.1
            keep &= rng.random(n) < 1.0 / (1.0 + power ** (-1.0 / 0.3))
        beam = hit[keep] % s.beams
        r, d, cos_i, refl = r[keep], d[keep], cos_i[keep], refl[keep]
        times = None if times is None else times[hit][keep].astype(np.float32)
        inten = refl * self.beam_gain[beam] * (0.3 + 0.7 * cos_i) * (1.0 - 0.4 * (r / s.max_range_m) ** 2)
        inten = inten + rng.normal(0.0, 1.0, len(r)) * fx.intensity_noise
        points = (d * r[:, None]).astype(np.float32)
        return Scan(points, np.clip(inten, 0.0, 1.0).astype(np.float32), times)


def simulate_scan(
    world: World | trimesh.Trimesh | RayScene,
    sensor: SensorModel,
    T_world_sensor: np.ndarray,
    rng: np.random.Generator,
    **kwargs,
) -> Scan:
    """One scan (for many, build a ``Lidar`` once: it holds the ray-casting scene)."""
    return Lidar(world, sensor, **kwargs).scan(T_world_sensor, rng)
