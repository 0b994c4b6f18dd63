"""Street networks (straight segments between nodes), clearance queries, routes and the drive path."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import gaussian_filter1d
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import dijkstra


@dataclass(frozen=True)
class Street:
    """A straight road segment between two nodes; the drive keeps lane_offset to the right of its centre."""

    a: int
    b: int
    half_width: float
    style: str
    lane_offset: float = 0.0
    dressed: bool = True  # False: no props along it (turnaround loops)


class Network:
    """Nodes (xy) joined by streets; answers clearance (distance outside the nearest road surface)."""

    def __init__(self) -> None:
        self.nodes: list[np.ndarray] = []
        self.streets: list[Street] = []
        self._adj: dict[int, dict[int, int]] = {}

    def add_node(self, xy) -> int:
        """Index of a node at xy (an existing node within 0.5 m is reused)."""
        xy = np.asarray(xy, dtype=np.float64)
        for i, p in enumerate(self.nodes):
            if np.hypot(*(p - xy)) < 0.5:
                return i
        self.nodes.append(xy)
        self._adj[len(self.nodes) - 1] = {}
        return len(self.nodes) - 1

    def add_street(
        self, a: int, b: int, half_width: float, style: str, lane_offset: float = 0.0, dressed: bool = True
    ) -> None:
        """Join two nodes (no-op if already joined)."""
        if a == b or b in self._adj[a]:
            return
        self._adj[a][b] = self._adj[b][a] = len(self.streets)
        self.streets.append(Street(a, b, half_width, style, lane_offset, dressed))

    def add_chain(
        self,
        points,
        half_width: float,
        style: str,
        lane_offset: float = 0.0,
        *,
        closed: bool = False,
        dressed: bool = True,
    ) -> list[int]:
        """Nodes along a polyline joined in order; returns their indices."""
        ids = [self.add_node(p) for p in points]
        pairs = list(zip(ids[:-1], ids[1:])) + ([(ids[-1], ids[0])] if closed else [])
        for a, b in pairs:
            self.add_street(a, b, half_width, style, lane_offset, dressed)
        return ids

    def neighbours(self, i: int) -> list[int]:
        return list(self._adj[i])

    def street_between(self, a: int, b: int) -> Street:
        return self.streets[self._adj[a][b]]

    def segments(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Street start points, end points (S,2) and half widths (S,)."""
        P = np.asarray(self.nodes)
        a = np.array([s.a for s in self.streets])
        b = np.array([s.b for s in self.streets])
        return P[a], P[b], np.array([s.half_width for s in self.streets])

    def clearance(self, xy: np.ndarray, *, across: float | None = None) -> np.ndarray:
        """Distance (m) of each point outside the nearest road surface (negative on a road).

        With ``across`` (a heading), streets within 25 deg of parallel to it are ignored: for objects
        that stand in their own road (parked cars, median barriers) only crossing roads count.
        """
        p0, p1, hw = self.segments()
        if across is not None:
            d = p1 - p0
            ang = np.arctan2(d[:, 1], d[:, 0]) - across
            keep = np.abs(np.sin(ang)) > np.sin(np.deg2rad(25))
            p0, p1, hw = p0[keep], p1[keep], hw[keep]
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        out = np.full(len(xy), np.inf)
        if len(p0) == 0:
            return out
        d = p1 - p0
        dd = np.maximum((d * d).sum(1), 1e-12)
        for s in range(0, len(xy), 4096):
            q = xy[s : s + 4096, None, :]
            t = np.clip(((q - p0) * d).sum(2) / dd, 0.0, 1.0)
            dist = np.linalg.norm(q - (p0 + t[..., None] * d), axis=2) - hw
            out[s : s + 4096] = dist.min(1)
        return out

    def bounds(self) -> tuple[np.ndarray, np.ndarray]:
        P = np.asarray(self.nodes)
        return P.min(0), P.max(0)


class Router:
    """Builds a route (node sequence) by random walks and shortest paths that never U-turn on a street."""

    def __init__(self, net: Network, rng: np.random.Generator, start: int):
        self.net, self.rng, self.nodes = net, rng, [start]

    def length(self) -> float:
        P = np.asarray(self.net.nodes)[self.nodes]
        return float(np.linalg.norm(np.diff(P, axis=0), axis=1).sum())

    def _prev(self) -> int | None:
        return self.nodes[-2] if len(self.nodes) > 1 else None

    def walk(self, length_m: float, allowed: set[int] | None = None) -> Router:
        """Non-backtracking random walk (within allowed nodes) until length_m more metres are driven."""
        target = self.length() + length_m
        while self.length() < target:
            cur, prev = self.nodes[-1], self._prev()
            options = [n for n in self.net.neighbours(cur) if n != prev and (allowed is None or n in allowed)]
            if not options:
                options = [prev]
            self.nodes.append(int(self.rng.choice(options)))
        return self

    def goto(self, goal: int) -> Router:
        """Shortest path to goal that never turns back on a street (except at dead ends).

        Searched over directed streets, so a route can leave a dead-end loop the way it came.
        """
        cur, prev = self.nodes[-1], self._prev()
        if cur == goal:
            return self
        P = np.asarray(self.net.nodes)
        edges = [(s.a, s.b) for s in self.net.streets] + [(s.b, s.a) for s in self.net.streets]
        index = {e: i for i, e in enumerate(edges)}
        length = [float(np.hypot(*(P[u] - P[v]))) for u, v in edges]
        source = len(edges)
        rows, cols, w = [], [], []
        for i, (u, v) in enumerate(edges):
            nxt = [x for x in self.net.neighbours(v) if x != u] or [u]
            for x in nxt:
                rows.append(i), cols.append(index[(v, x)]), w.append(length[index[(v, x)]])
        for x in self.net.neighbours(cur):
            if x != prev or len(self.net.neighbours(cur)) == 1:
                rows.append(source), cols.append(index[(cur, x)]), w.append(length[index[(cur, x)]])
        graph = csr_matrix((w, (rows, cols)), shape=(source + 1, source + 1))
        dist, pred = dijkstra(graph, indices=source, return_predecessors=True)
        arrivals = [i for i, (_, v) in enumerate(edges) if v == goal and np.isfinite(dist[i])]
        if not arrivals:
            raise ValueError(f"node {goal} unreachable from {cur}")
        state, back = min(arrivals, key=lambda i: dist[i]), []
        while state != source:
            back.append(edges[state][1])
            state = pred[state]
        self.nodes.extend(back[::-1])
        return self


def route_path(
    net: Network, nodes: list[int], *, step_m: float = 1.0, smooth_m: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """Drive path along a route: resampled, shifted to the lane and smoothed through corners.

    Returns the (M,2) path and the (M,) style of the street each sample lies on.
    """
    P = np.asarray(net.nodes)
    pts, offs, styles = [], [], []
    for a, b in zip(nodes[:-1], nodes[1:]):
        st = net.street_between(a, b)
        n = max(1, int(np.ceil(np.hypot(*(P[b] - P[a])) / step_m)))
        t = np.arange(n)[:, None] / n
        pts.append(P[a] + t * (P[b] - P[a]))
        offs += [st.lane_offset] * n
        styles += [st.style] * n
    pts.append(P[nodes[-1]][None])
    offs.append(offs[-1])
    styles.append(styles[-1])
    xy = np.concatenate(pts)
    sigma = smooth_m / step_m
    tangent = np.gradient(gaussian_filter1d(xy, sigma, axis=0, mode="nearest"), axis=0)
    tangent /= np.maximum(np.linalg.norm(tangent, axis=1, keepdims=True), 1e-9)
    right = np.stack([tangent[:, 1], -tangent[:, 0]], 1)
    xy = xy + right * gaussian_filter1d(np.asarray(offs, dtype=np.float64), sigma, mode="nearest")[:, None]
    return gaussian_filter1d(xy, sigma, axis=0, mode="nearest"), np.asarray(styles)
