"""Street layouts of each zone type: a jittered block grid, an open road with turnarounds, a car park, a corridor."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fact.sim.network import Network


@dataclass
class Zone:
    """Nodes of one zone, named junctions to attach other zones, and walls that enclose it (xy polylines)."""

    nodes: set[int]
    ports: dict[str, int]
    walls: list[np.ndarray] = field(default_factory=list)


def _unit(heading: float) -> np.ndarray:
    return np.array([np.cos(heading), np.sin(heading)])


def _left(heading: float) -> np.ndarray:
    return np.array([-np.sin(heading), np.cos(heading)])


def grid_zone(
    net: Network,
    rng: np.random.Generator,
    origin,
    blocks: tuple[int, int],
    block_m: tuple[float, float],
    *,
    half_width: float,
    style: str,
    lane_offset: float,
    anchor: str = "w",
    jitter_m: float = 5.0,
) -> Zone:
    """A grid of city blocks with random sizes and jittered inner intersections.

    Ports "w", "e", "s", "n" are the (unjittered) middles of the sides, "start" the south-west corner;
    the port named by ``anchor`` ("w" or "e") lands exactly on ``origin``.
    """
    nx, ny = blocks
    mx, my = nx // 2, ny // 2
    xs = np.concatenate([[0.0], np.cumsum(rng.uniform(*block_m, nx))])
    ys = np.concatenate([[0.0], np.cumsum(rng.uniform(*block_m, ny))])
    xs += origin[0] - (xs[0] if anchor == "w" else xs[-1])
    ys += origin[1] - ys[my]
    ids = np.zeros((nx + 1, ny + 1), dtype=int)
    for i, x in enumerate(xs):
        for j, y in enumerate(ys):
            port = (i in (0, nx) and j == my) or (j in (0, ny) and i == mx)
            free = np.array([i not in (0, nx), j not in (0, ny)]) & (not port)
            ids[i, j] = net.add_node(np.array([x, y]) + rng.uniform(-jitter_m, jitter_m, 2) * free)
    for i in range(nx + 1):
        for j in range(ny + 1):
            if i < nx:
                net.add_street(ids[i, j], ids[i + 1, j], half_width, style, lane_offset)
            if j < ny:
                net.add_street(ids[i, j], ids[i, j + 1], half_width, style, lane_offset)
    ports = {"w": ids[0, my], "e": ids[nx, my], "s": ids[mx, 0], "n": ids[mx, ny], "start": ids[0, 0]}
    return Zone(set(ids.ravel().tolist()), {k: int(v) for k, v in ports.items()})


def turnaround(net: Network, junction: int, heading: float, radius: float, half_width: float, style: str) -> set[int]:
    """A loop of road beyond a junction (heading points out of it), so routes turn without a U-turn."""
    J = net.nodes[junction]
    centre = J + radius * _unit(heading)
    angles = heading + np.pi + np.linspace(0, 2 * np.pi, 13)[:-1]
    pts = [J] + [centre + radius * _unit(a) for a in angles[1:]]
    return set(net.add_chain(pts, half_width, style, 0.0, closed=True, dressed=False))


def road_zone(
    net: Network,
    rng: np.random.Generator,
    start,
    heading: float,
    length_m: float,
    *,
    half_width: float,
    style: str,
    lane_offset: float,
    curve_deg_per_100m: float = 4.0,
    step_m: float = 50.0,
    loops: tuple[bool, bool] = (True, True),
    loop_radius_m: float = 30.0,
) -> Zone:
    """A long, gently curving road; optional turnaround loops at the start and end; ports start/end."""
    pts, h = [np.asarray(start, dtype=np.float64)], heading
    for _ in range(max(1, int(round(length_m / step_m)))):
        h += np.deg2rad(rng.uniform(-curve_deg_per_100m, curve_deg_per_100m) * step_m / 100.0)
        pts.append(pts[-1] + step_m * _unit(h))
    ids = net.add_chain(pts, half_width, style, lane_offset)
    nodes = set(ids)
    if loops[0]:
        nodes |= turnaround(net, ids[0], heading + np.pi, loop_radius_m, 5.0, style)
    if loops[1]:
        nodes |= turnaround(net, ids[-1], h, loop_radius_m, 5.0, style)
    return Zone(nodes, {"start": ids[0], "end": ids[-1]})


def carpark_zone(
    net: Network,
    rng: np.random.Generator,
    origin,
    size_m: tuple[float, float],
    *,
    aisle_spacing_m: float,
    half_width: float,
    style: str,
) -> Zone:
    """A rectangular car park: a perimeter lane and aisles across it; origin is the middle of the west side."""
    W, H = size_m
    x0, y0 = origin[0], origin[1] - H / 2
    n_aisles = max(1, int(W // aisle_spacing_m))
    xs = x0 + np.linspace(0, W, n_aisles + 1)
    south = [net.add_node((x, y0)) for x in xs]
    north = [net.add_node((x, y0 + H)) for x in xs]
    west_mid = net.add_node((x0, y0 + H / 2))
    east_mid = net.add_node((x0 + W, y0 + H / 2))
    for a, b in zip(south[:-1], south[1:]):
        net.add_street(a, b, half_width, style)
    for a, b in zip(north[:-1], north[1:]):
        net.add_street(a, b, half_width, style)
    for k, (s, n) in enumerate(zip(south, north)):
        mids = [west_mid] if k == 0 else [east_mid] if k == n_aisles else []
        if not mids and rng.random() < 0.3:
            continue  # some aisles missing: the lot is not a perfect lattice
        net.add_chain([net.nodes[s], *[net.nodes[m] for m in mids], net.nodes[n]], half_width, style)
    nodes = set(south) | set(north) | {west_mid, east_mid}
    return Zone(nodes, {"w": west_mid, "e": east_mid, "start": west_mid})


def corridor_zone(
    net: Network,
    start,
    heading: float,
    length_m: float,
    *,
    width_m: float,
    style: str,
    plazas: tuple[bool, bool] = (True, True),
    plaza_radius_m: float = 7.0,
) -> Zone:
    """A long straight narrow passage; walled turning plazas at the closed ends; ports start/end."""
    start = np.asarray(start, dtype=np.float64)
    end = start + length_m * _unit(heading)
    ids = net.add_chain([start, end], width_m / 2, style)
    nodes, walls = set(ids), []
    for closed, junction, h in zip(plazas, ids, (heading + np.pi, heading)):
        if not closed:
            continue
        loop_hw = 3.0
        nodes |= turnaround(net, junction, h, plaza_radius_m, loop_hw, style)
        # A square room around the loop, open towards the corridor.
        c = net.nodes[junction] + plaza_radius_m * _unit(h)
        half = plaza_radius_m + loop_hw + 0.6
        corners = [c + half * (sx * _unit(h) + sy * _left(h)) for sx, sy in ((-1, -1), (1, -1), (1, 1), (-1, 1))]
        walls.append(np.array(corners + [corners[0]]))
    return Zone(nodes, {"start": ids[0], "end": ids[1]}, walls)
