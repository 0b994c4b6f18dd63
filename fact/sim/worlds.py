"""Procedural worlds: a street network of one style (or a mixed route through several), dressed with props,
on uneven ground, with the drive path along the streets. Deterministic from (style, seed, length, params)."""

from __future__ import annotations

import zlib
from dataclasses import asdict, dataclass, field, replace
from functools import cached_property
from typing import Any

import numpy as np
import pydantic
import trimesh
from scipy.spatial import cKDTree

from fact.errors import FactError
from fact.sim.dressing import (
    DRESSERS,
    CorridorParams,
    Site,
    enclosure,
)
from fact.sim.layouts import Zone, carpark_zone, corridor_zone, grid_zone, road_zone
from fact.sim.network import Network, Router, route_path
from fact.sim.props import MeshBuilder
from fact.sim.terrain import Terrain, ground_mesh

STYLES = ("urban", "suburban", "highway", "carpark", "corridor", "mixed")
# Ground per style: swell amplitude (m), small bumps (m), overall grade.
TERRAIN = {
    "urban": (0.3, 0.02, 0.004),
    "suburban": (0.6, 0.03, 0.01),
    "highway": (0.8, 0.03, 0.012),
    "carpark": (0.05, 0.015, 0.002),
    "corridor": (0.05, 0.01, 0.0),
    "mixed": (0.3, 0.02, 0.004),
}


@dataclass(frozen=True)
class MixedParams:
    """A route through zones: urban blocks, optional suburbs west of them, open road east to a car park
    and a dead-end corridor beyond it; each lap walks each zone for the given length."""

    urban_blocks: tuple[int, int] = (2, 2)
    urban_walk_m: float = 300.0
    suburban_blocks: tuple[int, int] = (2, 1)
    suburban_walk_m: float = 0.0  # 0: no suburbs
    highway_m: float = 200.0
    carpark_walk_m: float = 250.0
    corridor_m: float = 120.0
    urban: dict[str, Any] = field(default_factory=dict)
    suburban: dict[str, Any] = field(default_factory=dict)
    highway: dict[str, Any] = field(default_factory=dict)
    carpark: dict[str, Any] = field(default_factory=dict)
    corridor: dict[str, Any] = field(default_factory=dict)


PARAMS: dict[str, type] = {name: cls for name, (cls, _) in DRESSERS.items()} | {"mixed": MixedParams}


@dataclass
class World:
    """A world mesh (float64 world coordinates), per-face reflectivity, ground and the drive path."""

    mesh: trimesh.Trimesh
    path: np.ndarray  # (M,2) drive path in world xy, in driving order, ~1 m spacing
    style: str
    seed: int
    reflectivity: np.ndarray  # (F,) float32 in [0,1]
    terrain: Terrain
    network: Network
    path_style: np.ndarray  # (M,) style of the street under each path sample
    params: dict = field(default_factory=dict)

    def ground_height(self, xy: np.ndarray) -> np.ndarray:
        """Road surface height at (N,2) points."""
        return self.terrain.height(xy)

    def style_at(self, xy: np.ndarray) -> np.ndarray:
        """Style of the street under (N,2) points on or near the path (nearest path sample)."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        return self.path_style[cKDTree(self.path).query(xy)[1]]

    @cached_property
    def path_s(self) -> np.ndarray:
        """(M,) arc length (m) along the drive path at each sample."""
        return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(self.path, axis=0), axis=1))])

    @property
    def path_length_m(self) -> float:
        return float(self.path_s[-1])

    @property
    def n_triangles(self) -> int:
        return len(self.mesh.faces)


def style_params(style: str, params: dict[str, Any]):
    """Validated parameter object of a style; FactError naming the bad key or value."""
    if style not in PARAMS:
        raise FactError(f"unknown world style {style!r}; choose one of {list(STYLES)}")
    cls = PARAMS[style]
    known = cls.__dataclass_fields__.keys()
    unknown = sorted(set(params) - set(known))
    if unknown:
        raise FactError(f"unknown {style} world parameter {unknown[0]!r}; known: {', '.join(known)}")
    try:
        p = pydantic.TypeAdapter(cls).validate_python(dict(params))
    except pydantic.ValidationError as exc:
        err = exc.errors()[0]
        raise FactError(f"{style} world parameter {'.'.join(map(str, err['loc']))}: {err['msg']}") from None
    if style == "mixed":
        for sub in ("urban", "suburban", "highway", "carpark", "corridor"):
            style_params(sub, getattr(p, sub))
    return p


def build_world(style: str, seed: int = 0, length_m: float = 1000.0, **params: Any) -> World:
    """Build a world of a style whose drive path is at least length_m long (revisiting streets)."""
    p = style_params(style, params)
    if length_m <= 0:
        raise FactError(f"world length_m must be positive, got {length_m}")
    rng = np.random.default_rng([seed, zlib.crc32(style.encode())])
    net = Network()
    layout = _mixed if style == "mixed" else _single
    route, walls, zone_params = layout(net, rng, style, length_m, p)
    path, path_style = route_path(net, route)
    terrain = Terrain(seed, **dict(zip(("swell_m", "bump_m", "grade"), TERRAIN[style])))
    mb = MeshBuilder()
    lo, hi = net.bounds()
    ground_mesh(mb, terrain, net.clearance, lo - 100.0, hi + 100.0)
    site = Site(mb, net, terrain, rng)
    for k, street in enumerate(net.streets):
        if street.dressed:
            DRESSERS[street.style][1](site, k, zone_params[street.style])
    for wall in walls:
        enclosure(site, wall, zone_params["corridor"])
    mesh, refl = mb.build()
    return World(mesh, path, style, seed, refl, terrain, net, path_style, asdict(p))


def _single(net: Network, rng: np.random.Generator, style: str, length_m: float, p):
    """Layout and route of a one-style world."""
    zone = _zone(net, rng, style, (0.0, 0.0), p, length_m)
    r = Router(net, rng, zone.ports["start"])
    if style in ("highway", "corridor"):  # laps: out, round the far loop, back, round the near loop
        ends = [zone.ports["end"], zone.ports["start"]]
        while r.length() < length_m:
            r.goto(ends[0])
            ends.reverse()
    else:
        r.walk(length_m)
    return r.nodes, zone.walls, {style: p, "corridor": p if style == "corridor" else CorridorParams()}


def _zone(net: Network, rng: np.random.Generator, style: str, origin, p, length_m: float, **kw) -> Zone:
    """One zone of a style at origin, sized from the route length unless the params say otherwise."""
    if style in ("urban", "suburban"):
        per_block = 250.0 if style == "urban" else 400.0
        nb = np.sqrt(max(length_m, 1.0) / per_block)
        blocks = kw.pop("blocks", None) or p.blocks or (int(np.clip(round(nb), 1, 5)), int(np.clip(nb, 1, 5)))
        return grid_zone(
            net, rng, origin, tuple(blocks), p.block_m, half_width=p.road_half_width_m, style=style,
            lane_offset=p.lane_offset_m, **kw,
        )  # fmt: skip
    if style == "highway":
        length = p.road_length_m or float(np.clip(0.35 * length_m, 150.0, 2000.0))
        return road_zone(
            net, rng, origin, kw.pop("heading", 0.0), length, half_width=p.road_half_width_m, style=style,
            lane_offset=p.lane_offset_m, curve_deg_per_100m=p.curve_deg_per_100m, **kw,
        )  # fmt: skip
    if style == "carpark":
        return carpark_zone(
            net, rng, origin, p.size_m, aisle_spacing_m=p.aisle_spacing_m, half_width=p.aisle_half_width_m, style=style
        )
    length = p.corridor_length_m or float(np.clip(0.4 * length_m, 60.0, 800.0))
    return corridor_zone(net, origin, kw.pop("heading", 0.0), length, width_m=p.width_m, style=style, **kw)


def _mixed(net: Network, rng: np.random.Generator, style: str, length_m: float, p: MixedParams):
    """Urban blocks, suburbs (optional), open road, car park and corridor in a row; laps until length_m."""
    zp = {s: style_params(s, getattr(p, s)) for s in ("urban", "suburban", "highway", "carpark", "corridor")}
    city = _zone(net, rng, "urban", (0.0, 0.0), zp["urban"], 0, blocks=p.urban_blocks)
    suburbs = None
    if p.suburban_walk_m > 0:
        at = net.nodes[city.ports["w"]] - (60.0, 0.0)
        suburbs = _zone(net, rng, "suburban", at, zp["suburban"], 0, blocks=p.suburban_blocks, anchor="e")
        sp = zp["suburban"]
        net.add_street(suburbs.ports["e"], city.ports["w"], sp.road_half_width_m, "suburban", sp.lane_offset_m)
    road_p = replace(zp["highway"], road_length_m=p.highway_m)
    road = _zone(net, rng, "highway", net.nodes[city.ports["e"]], road_p, 0, loops=(False, False))
    lot = _zone(net, rng, "carpark", net.nodes[road.ports["end"]], zp["carpark"], 0)
    corr_p = replace(zp["corridor"], corridor_length_m=p.corridor_m)
    corridor = _zone(net, rng, "corridor", net.nodes[lot.ports["e"]], corr_p, 0, plazas=(False, True))
    r = Router(net, rng, city.ports["e"]).walk(p.urban_walk_m, city.nodes)
    while True:  # at least one lap
        if suburbs is not None:
            r.goto(city.ports["w"]).walk(p.suburban_walk_m, suburbs.nodes).goto(city.ports["w"])
        r.goto(city.ports["e"]).goto(lot.ports["w"]).walk(p.carpark_walk_m, lot.nodes)
        r.goto(corridor.ports["end"]).goto(lot.ports["e"]).goto(city.ports["e"]).walk(p.urban_walk_m, city.nodes)
        if r.length() >= length_m:
            break
    return r.nodes, corridor.walls, zp
