"""Moving actors: oncoming vehicles and walking pedestrians that move between scans (and so are in one scan's
place and not the other's, as in real drives).

An actor follows the world's drive path at a lateral offset: vehicles in the oncoming lane (the street's
centre mirrored past the drive's lane offset), pedestrians on the sidewalks of urban and suburban streets,
either way along them. Its place at time t is the path point at arc length s0 + speed t (a box on the ground,
headed along the path); one revolution sees it where it is at the scan's time. Streets of other styles
(highway pedestrians, car parks, corridors) get only what their style has a lane for.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
import trimesh

from fact.sim.worlds import World, style_params

ActorKind = Literal["vehicle", "pedestrian"]
SIZES: dict[ActorKind, tuple[float, float, float]] = {"vehicle": (4.5, 1.8, 1.5), "pedestrian": (0.5, 0.6, 1.75)}
REFLECTIVITY: dict[ActorKind, float] = {"vehicle": 0.5, "pedestrian": 0.3}
VEHICLE_SPEED_MPS = (6.0, 14.0)
WALKING_SPEED_MPS = (0.9, 1.7)
VERGE_M = 1.0  # a suburban street's pedestrians walk this far outside the road edge


@dataclass(frozen=True)
class Actor:
    """One moving actor: where it starts on the path (m), its signed lateral offset (m, left positive), its
    signed speed along the path (m/s) and its kind."""

    kind: ActorKind
    s0: float
    offset: float
    speed: float


def _lanes(world: World, i: int) -> tuple[float | None, tuple[float, float] | None]:
    """At path sample i: the oncoming lane's offset from the path (None without one) and the two sidewalks'
    (None without)."""
    style = str(world.path_style[i])
    p = style_params(style, world.params if style == world.style else {})  # a mixed world's streets: defaults
    hw, lane = getattr(p, "road_half_width_m", None), getattr(p, "lane_offset_m", None)
    if hw is None or lane is None:
        return None, None
    walk = getattr(p, "sidewalk_m", None)
    side = walk / 2 if walk is not None else VERGE_M if style == "suburban" else None
    sidewalks = None if side is None else (lane + hw + side, lane - hw - side)  # left, right of the path
    return 2 * lane, sidewalks


def place_actors(
    world: World, rng: np.random.Generator, *, vehicles_per_km: float = 0.0, pedestrians_per_km: float = 0.0
) -> list[Actor]:
    """Actors spread uniformly along the world's path at the given densities, where the street has a lane or
    a sidewalk for them."""
    length, s_path = world.path_length_m, world.path_s
    out: list[Actor] = []
    for kind, density in (("vehicle", vehicles_per_km), ("pedestrian", pedestrians_per_km)):
        for s0 in rng.uniform(0.0, length, rng.poisson(density * length / 1000.0)):
            oncoming, sidewalks = _lanes(world, int(np.searchsorted(s_path, s0).clip(0, len(s_path) - 1)))
            if kind == "vehicle" and oncoming is not None:
                out.append(Actor("vehicle", float(s0), oncoming, -float(rng.uniform(*VEHICLE_SPEED_MPS))))
            elif kind == "pedestrian" and sidewalks is not None:
                speed = float(rng.uniform(*WALKING_SPEED_MPS)) * rng.choice([-1.0, 1.0])
                out.append(Actor("pedestrian", float(s0), float(sidewalks[rng.integers(2)]), speed))
    return out


def actors_mesh(world: World, actors: list[Actor], t: float) -> tuple[trimesh.Trimesh, np.ndarray] | None:
    """The actors at time t as one mesh of boxes and its per-face reflectivity; None without actors."""
    if not actors:
        return None
    s_path = world.path_s
    tangent = np.gradient(world.path, axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    boxes, refl = [], []
    for a in actors:
        s = np.clip(a.s0 + a.speed * t, 0.0, s_path[-1])
        u = np.array([np.interp(s, s_path, tangent[:, 0]), np.interp(s, s_path, tangent[:, 1])])
        u /= max(np.linalg.norm(u), 1e-9)
        xy = np.array([np.interp(s, s_path, world.path[:, 0]), np.interp(s, s_path, world.path[:, 1])])
        xy += a.offset * np.array([-u[1], u[0]])
        size = SIZES[a.kind]
        T = np.eye(4)
        T[:2, :2] = [[u[0], -u[1]], [u[1], u[0]]]
        T[:3, 3] = [xy[0], xy[1], float(world.ground_height(xy[None])[0]) + size[2] / 2]
        boxes.append(trimesh.creation.box(extents=size, transform=T))
        refl.append(np.full(len(boxes[-1].faces), REFLECTIVITY[a.kind], np.float32))
    return trimesh.util.concatenate(boxes), np.concatenate(refl)
