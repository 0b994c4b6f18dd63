"""Style parameters and the dressers that line each street with the props of its style.

A dresser walks along one street in its local frame (tangent u, left normal n) and places props
on both sides; every prop is kept only where it clears all roads, so intersections, plaza mouths
and crossing streets stay open without special cases.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from fact.sim import props
from fact.sim.network import Network
from fact.sim.props import MeshBuilder
from fact.sim.terrain import Terrain

Range = tuple[float, float]


@dataclass(frozen=True)
class UrbanParams:
    """Dense blocks: contiguous buildings on sidewalks, parked cars, street lamps, some tree-lined streets."""

    blocks: tuple[int, int] | None = None  # default: from the route length
    block_m: Range = (60.0, 110.0)
    road_half_width_m: float = 6.0
    lane_offset_m: float = 1.8
    sidewalk_m: float = 3.0
    building_height_m: Range = (8.0, 32.0)
    gap_prob: float = 0.25
    tree_street_prob: float = 0.3
    car_density: float = 0.5
    pole_spacing_m: float = 30.0
    facade_relief: float = 0.0  # share of buildings whose street facade has piers, spandrels and windows


@dataclass(frozen=True)
class SuburbanParams:
    """Houses set back on lots, fences, trees, bushes, gaps, few cars."""

    blocks: tuple[int, int] | None = None
    block_m: Range = (90.0, 150.0)
    road_half_width_m: float = 5.0
    lane_offset_m: float = 1.5
    setback_m: Range = (5.0, 12.0)
    lot_m: Range = (14.0, 26.0)
    house_height_m: Range = (3.0, 6.5)
    empty_lot_prob: float = 0.2
    fence_prob: float = 0.6
    tree_spacing_m: float = 12.0
    car_density: float = 0.15
    facade_relief: float = 0.0  # share of houses whose street facade has piers, spandrels and windows


@dataclass(frozen=True)
class HighwayParams:
    """Open road: guard rails, a median barrier, sparse lamp poles and signs, a few roadside trees."""

    road_length_m: float | None = None  # default: from the route length
    road_half_width_m: float = 12.0
    lane_offset_m: float = 5.5
    curve_deg_per_100m: float = 4.0
    pole_spacing_m: float = 60.0
    median_barrier: bool = True
    sign_spacing_m: float = 300.0
    roadside_per_km: float = 6.0


@dataclass(frozen=True)
class CarparkParams:
    """A large flat lot: sparse parked cars in rows, tall light poles, a few curbed islands."""

    size_m: Range = (140.0, 100.0)
    aisle_spacing_m: float = 35.0
    aisle_half_width_m: float = 3.5
    occupancy: float = 0.2
    pole_spacing_m: float = 32.0
    island_prob: float = 0.3


@dataclass(frozen=True)
class CorridorParams:
    """Long straight walls close on both sides; rare pillars are the only features along the axis."""

    corridor_length_m: float | None = None  # default: from the route length
    width_m: float = 8.0
    wall_height_m: Range = (3.0, 6.0)
    features_per_100m: float = 0.5
    roof: bool = False


class Site:
    """What a dresser needs: the mesh builder, network, terrain and a random generator."""

    def __init__(self, mb: MeshBuilder, net: Network, terrain: Terrain, rng: np.random.Generator):
        self.mb, self.net, self.terrain, self.rng = mb, net, terrain, rng

    def frame(self, k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, float, float]:
        """Street k's start point, unit tangent, left normal, length and heading."""
        s = self.net.streets[k]
        p0, p1 = self.net.nodes[s.a], self.net.nodes[s.b]
        d = p1 - p0
        L = float(np.hypot(*d))
        u = d / L
        return p0, u, np.array([-u[1], u[0]]), L, float(np.arctan2(u[1], u[0]))

    def clear(self, xy: np.ndarray, margin: float, across: float | None = None) -> bool:
        return bool((self.net.clearance(xy, across=across) >= margin).all())

    def footprint_clear(self, centre, yaw: float, length: float, width: float, margin: float, across=None) -> bool:
        """Whether a rectangle (centred, length along yaw) clears the roads, sampled every ~2 m on its outline."""
        u, n = np.array([np.cos(yaw), np.sin(yaw)]), np.array([-np.sin(yaw), np.cos(yaw)])
        a = np.linspace(-0.5, 0.5, max(2, int(length / 2) + 2))
        b = np.linspace(-0.5, 0.5, max(2, int(width / 2) + 2))
        pts = [np.outer(a * length, u) + s * width / 2 * n for s in (-1, 1)]
        pts += [np.outer(b * width, n) + s * length / 2 * u for s in (-1, 1)]
        return self.clear(np.concatenate(pts + [np.zeros((1, 2))]) + centre, margin, across)

    def z_min(self, xy: np.ndarray) -> float:
        """Lowest ground under some points, minus a little so props sit in the ground, not above it."""
        return float(self.terrain.height(np.atleast_2d(xy)).min()) - 0.1

    def line(
        self, p0, p1, piece_m: float, margin: float, build: Callable[[np.ndarray, np.ndarray, float], None]
    ) -> None:
        """Split a line into pieces and build those that clear the roads (gaps open where a road crosses)."""
        p0, p1 = np.asarray(p0, dtype=np.float64), np.asarray(p1, dtype=np.float64)
        n = max(1, int(np.ceil(np.hypot(*(p1 - p0)) / piece_m)))
        knots = p0 + np.linspace(0, 1, n + 1)[:, None] * (p1 - p0)
        c = self.net.clearance(np.concatenate([knots, (knots[:-1] + knots[1:]) / 2]))
        ok = np.minimum(np.minimum(c[: n + 1][:-1], c[: n + 1][1:]), c[n + 1 :]) >= margin
        for i in np.flatnonzero(ok):
            build(knots[i], knots[i + 1], self.z_min(knots[i : i + 2]))

    def along(self, k: int, side: float, offset: float, spacing: Range, margin: float, place, *, across=False, **kw):
        """Call place(site, xy, heading, **kw) at random spacings along street k at a lateral offset, where clear."""
        p0, u, n, L, h = self.frame(k)
        s = self.rng.uniform(0, spacing[1])
        while s < L:
            xy = p0 + s * u + side * offset * n
            if self.clear(xy[None], margin, h if across else None):
                place(self, xy, h, **kw)
            s += self.rng.uniform(*spacing)

    def sidewalk(self, k: int, road_hw: float, width: float, curb_h: float = 0.14) -> None:
        """Raised sidewalks with curbs on both sides of street k, cut where other roads cross."""
        p0, u, n, L, _ = self.frame(k)
        s = np.linspace(0, L, max(2, int(L / 4) + 1))
        centre = p0 + s[:, None] * u
        profile = np.array(
            [[road_hw, -0.05], [road_hw, curb_h], [road_hw + width, curb_h], [road_hw + width + 0.4, -0.05]]
        )
        for side in (-1.0, 1.0):
            prof = profile * (side, 1.0)
            edge = centre + side * (road_hw + 0.3) * n
            ok = self.net.clearance(edge) >= -0.35
            ok &= self.net.clearance(edge + side * width * n) >= -0.35
            for run in np.split(np.arange(len(s)), np.flatnonzero(np.diff(ok.astype(int))) + 1):
                if ok[run[0]] and len(run) > 1:
                    z = self.terrain.height(centre[run] + side * road_hw * n)
                    props.ribbon(self.mb, centre[run], np.tile(n, (len(run), 1)), prof, z, 0.25)


def dress_urban(site: Site, k: int, p: UrbanParams) -> None:
    """Sidewalks, contiguous building rows, parked cars, lamps, signs, trees on some streets."""
    rng, hw = site.rng, p.road_half_width_m
    site.sidewalk(k, hw, p.sidewalk_m)
    p0, u, n, L, h = site.frame(k)
    setback = hw + p.sidewalk_m
    for side in (-1.0, 1.0):
        s = rng.uniform(0, 10)
        while s < L:
            f = rng.uniform(10, 30)
            depth, height = rng.uniform(12, 25), rng.uniform(*p.building_height_m)
            off = setback + rng.uniform(0, 1.5) * (rng.random() < 0.4)
            xy = p0 + (s + f / 2) * u + side * off * n
            yaw = h if side > 0 else h + np.pi
            if site.footprint_clear(xy + side * depth * 0.8 * n, yaw, f, depth * 1.6, p.sidewalk_m - 0.5):
                relief = p.facade_relief > 0 and rng.random() < p.facade_relief  # no draw when off: same worlds
                props.building(site.mb, rng, (*xy, site.z_min(xy)), yaw, f, depth, height, ledges=True, relief=relief)
            s += f + (rng.uniform(2, 8) if rng.random() < p.gap_prob else 0.0)
        if rng.random() < p.car_density:
            site.along(k, side, hw - 1.2, (5.5, 9.0), 0.5, _maybe_car, across=True, density=p.car_density)
        site.along(k, side, hw + 0.6, (p.pole_spacing_m * 0.8, p.pole_spacing_m * 1.6), 0.2, _lamp)
        if rng.random() < p.tree_street_prob:
            site.along(k, side, hw + 1.5, (8, 14), 0.8, _tree, heights=(5, 10))
        if rng.random() < 0.5:
            site.along(k, side, hw + 0.4, (40, 120), 0.2, _sign)


def dress_suburban(site: Site, k: int, p: SuburbanParams) -> None:
    """Houses on lots with front and side fences, trees and bushes on the verge, sparse cars."""
    rng, hw = site.rng, p.road_half_width_m
    p0, u, n, L, h = site.frame(k)
    for side in (-1.0, 1.0):
        s = rng.uniform(0, 10)
        yaw = h if side > 0 else h + np.pi
        while s < L:
            lot = rng.uniform(*p.lot_m)
            a, b = p0 + s * u, p0 + (s + lot) * u
            if rng.random() > p.empty_lot_prob:
                f, depth, height = min(lot - 3, rng.uniform(8, 14)), rng.uniform(8, 12), rng.uniform(*p.house_height_m)
                xy = p0 + (s + lot / 2) * u + side * (hw + rng.uniform(*p.setback_m)) * n
                if site.footprint_clear(xy + side * depth * 0.8 * n, yaw, f + 1, depth * 1.6 + 1, 3.0):
                    relief = p.facade_relief > 0 and rng.random() < p.facade_relief  # no draw when off
                    props.building(
                        site.mb, rng, (*xy, site.z_min(xy)), yaw, f, depth, height, gable=True, relief=relief
                    )
                if rng.random() < 0.3:  # in the driveway
                    _car(site, a + (lot * 0.2) * u + side * (hw + 3.5) * n, h + np.pi / 2)
            if rng.random() < p.fence_prob:
                fence = _fence(site, rng.uniform(0.9, 1.8), solid=rng.random() < 0.5)
                front, gate = side * (hw + 1.5) * n, rng.uniform(0.3, 0.7)
                site.line(a + front, a + gate * (b - a) + front, 2.5, 0.8, fence)
                site.line(a + (gate + 0.15) * (b - a) + front, b + front, 2.5, 0.8, fence)
                site.line(a + front, a + front + side * 20 * n, 2.5, 0.8, fence)
            s += lot
        site.along(k, side, hw + 1.8, (p.tree_spacing_m * 0.5, p.tree_spacing_m * 1.5), 0.5, _tree, heights=(4, 12))
        site.along(k, side, hw + 2.5, (6, 30), 1.5, _bush)
        site.along(k, side, hw - 1.1, (6, 12), 0.3, _maybe_car, across=True, density=p.car_density)
        site.along(k, side, hw + 0.5, (40, 80), 0.2, _lamp)


def dress_highway(site: Site, k: int, p: HighwayParams) -> None:
    """Guard rails on both edges, a median barrier, sparse lamps and signs; otherwise open."""
    p0, u, n, L, h = site.frame(k)
    hw = site.net.streets[k].half_width
    for side in (-1.0, 1.0):
        rail = side * (hw + 0.6) * n
        site.line(p0 + rail, p0 + L * u + rail, 3.0, 0.3, lambda a, b, z: props.guard_rail_piece(site.mb, a, b, z))
        site.along(k, side, hw + 2.0, (p.pole_spacing_m * 0.9, p.pole_spacing_m * 1.1), 1.0, _lamp, height=10.0)
        signs = (p.sign_spacing_m * 0.5, p.sign_spacing_m * 1.5)
        site.along(k, side, hw + 1.5, signs, 0.5, _sign, height=2.5, width=1.8)
        if p.roadside_per_km > 0:
            gap = 1000.0 / p.roadside_per_km
            site.along(k, side, site.rng.uniform(15, 40), (gap * 0.3, gap * 1.7), 5.0, _tree, heights=(4, 10))
    if p.median_barrier and hw > 6:
        for a, b in _pieces(p0, p0 + L * u, 4.0):
            if site.clear(np.stack([a, b]), 0.5, across=h):
                props.segment_box(site.mb, a, b, site.z_min(np.stack([a, b])), 0.8, 0.5, 0.3)


def dress_carpark(site: Site, k: int, p: CarparkParams) -> None:
    """Rows of parking stalls along an aisle, mostly empty; light poles; occasional curbed islands."""
    rng, hw = site.rng, site.net.streets[k].half_width
    p0, u, n, L, _ = site.frame(k)
    for side in (-1.0, 1.0):
        stalls = dict(density=p.occupancy, turn=np.pi / 2, kerbside=False)
        site.along(k, side, hw + 2.6, (2.6, 2.6), 0.0, _maybe_car, **stalls)
        site.along(k, side, hw + 5.6, (p.pole_spacing_m * 0.8, p.pole_spacing_m * 1.2), 2.0, _lamp, height=9.0)
        if rng.random() < p.island_prob:
            a = rng.uniform(0, L * 0.5)
            b = min(L, a + rng.uniform(10, 30))
            s = np.linspace(a, b, max(2, int((b - a) / 4)))
            pts = p0 + s[:, None] * u + side * (hw + 5.6) * n
            if site.clear(pts, 0.5):
                prof = np.array([[-0.6, -0.05], [-0.6, 0.15], [0.6, 0.15], [0.6, -0.05]])
                props.ribbon(site.mb, pts, np.tile(n, (len(s), 1)), prof, site.terrain.height(pts), 0.3)


def dress_corridor(site: Site, k: int, p: CorridorParams) -> None:
    """Walls right at the road edge on both sides (one height per side), rare pillars, optional roof."""
    rng = site.rng
    p0, u, n, L, h = site.frame(k)
    hw = site.net.streets[k].half_width
    heights = rng.uniform(*p.wall_height_m, 2)
    for side, wh in zip((-1.0, 1.0), heights):
        off = side * (hw + 0.15) * n
        site.line(p0 + off, p0 + L * u + off, 1.0, 0.0, _wall(site, wh))
        rate = p.features_per_100m / 100.0
        for s in np.sort(rng.uniform(0, L, rng.poisson(rate * L))):
            xy = p0 + s * u + side * (hw - 0.1) * n
            if site.clear(xy[None], -0.6, across=h):
                props.box(site.mb, (*xy, site.z_min(xy)), (0.6, 0.6, wh), h, 0.4)
    if p.roof:
        mid, top = p0 + L / 2 * u, float(site.terrain.height(p0 + L / 2 * u)[0]) + heights.min()
        props.box(site.mb, (*mid, top), (L, 2 * hw + 0.6, 0.3), h, 0.3)


def enclosure(site: Site, polyline: np.ndarray, p: CorridorParams) -> None:
    """Walls along a closed outline (a corridor's plaza), open where roads pass through."""
    wh = site.rng.uniform(*p.wall_height_m)
    for a, b in zip(polyline[:-1], polyline[1:]):
        site.line(a, b, 2.0, 0.0, _wall(site, wh))


def _pieces(a: np.ndarray, b: np.ndarray, piece_m: float):
    n = max(1, int(np.ceil(np.hypot(*(b - a)) / piece_m)))
    knots = a + np.linspace(0, 1, n + 1)[:, None] * (b - a)
    return zip(knots[:-1], knots[1:])


def _wall(site: Site, height: float):
    return lambda a, b, z: props.segment_box(site.mb, a, b, z, height + 0.1, 0.3, 0.45)


def _fence(site: Site, height: float, solid: bool):
    return lambda a, b, z: props.fence_piece(site.mb, a, b, z, height, solid=solid)


def _lamp(site: Site, xy, heading: float, height: float = 7.0) -> None:
    props.pole(site.mb, (*xy, site.z_min(xy)), height + site.rng.uniform(-0.5, 0.5), radius=0.12, arm=1.5)


def _sign(site: Site, xy, heading: float, height: float = 2.2, width: float = 0.8) -> None:
    props.sign(site.mb, (*xy, site.z_min(xy)), heading, height, width)


def _tree(site: Site, xy, heading: float, heights: Range) -> None:
    props.tree(site.mb, site.rng, (*xy, site.z_min(xy)), site.rng.uniform(*heights))


def _bush(site: Site, xy, heading: float) -> None:
    props.bush(site.mb, site.rng, (*xy, site.z_min(xy)), site.rng.uniform(0.5, 1.5))


def _car(site: Site, xy, yaw: float, across: float | None = None) -> None:
    """A car if its footprint clears the roads (with across: only crossing roads, for kerbside parking)."""
    if site.footprint_clear(xy, yaw, 4.8, 2.0, 0.1, across=across):
        props.car(site.mb, site.rng, (*xy, site.z_min(xy) + 0.1), yaw)


def _maybe_car(site: Site, xy, heading: float, density: float, turn: float = 0.0, kerbside: bool = True) -> None:
    if site.rng.random() < density:
        yaw = heading + turn
        _car(site, xy, yaw, yaw if kerbside else None)


DRESSERS: dict[str, tuple[type, Callable]] = {
    "urban": (UrbanParams, dress_urban),
    "suburban": (SuburbanParams, dress_suburban),
    "highway": (HighwayParams, dress_highway),
    "carpark": (CarparkParams, dress_carpark),
    "corridor": (CorridorParams, dress_corridor),
}
