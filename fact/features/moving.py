"""Moving objects of a registered pair: compact clusters of one cloud that lie in the other's free space.

A car that drove on between the scans is in one cloud where the other sensor's rays passed through to the
ground or a wall behind it. A point p of cloud A conflicts with cloud B when every ray of B near p's direction
from B's sensor (its range-image pixel and the eight around it) measured a return more than ``margin_m`` beyond
p. A misaligned pair makes conflicts too (a wall shifted toward the other sensor, the ground at grazing rays),
but they spread over whole surfaces and lie beside the other cloud's copy of that surface; a moving
object's conflicts form one compact, upright cluster clear of the other cloud. So only clusters of
conflicting points (linked within ``link_m``) at most ``max_extent_m`` across, at least ``min_height_m`` tall
and a median ``clear_m`` or more from the other cloud count as moving. An object's lower body is often missed (the other sensor's rays
through it meet the ground just behind, too near to count); growing the clusters into it was measured and
lost accuracy. The other cloud's points in their shadow (behind them seen from A's sensor) go too: A could
not see there. Pixels with no return are no evidence either way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.ndimage import minimum_filter
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from fact.sensors import SensorModel


@dataclass(frozen=True)
class MovingRule:
    """What counts as a moving object (see the module's text)."""

    margin_m: float = 1.0
    link_m: float = 0.7
    max_extent_m: float = 8.0
    min_height_m: float = 0.4
    min_points: int = 5
    clear_m: float = 0.6


class RangeImage:
    """Nearest return per pixel of a cloud seen from its sensor: azimuth columns of twice the sensor's step,
    elevation rows of its mean beam spacing."""

    def __init__(self, points: np.ndarray, viewpoint: np.ndarray, sensor: SensorModel):
        self.viewpoint = np.asarray(viewpoint, np.float64)
        self.cols = max(1, sensor.azimuth_steps // 2)
        self.row_rad = sensor.vertical_resolution_rad
        self.el0 = sensor.elevation_min_rad - 2 * self.row_rad
        self.rows = int(np.ceil((sensor.elevation_max_rad - self.el0) / self.row_rad)) + 3
        self.nearest = np.full(self.rows * self.cols, np.inf)
        pix, r = self.pixels(points)
        np.minimum.at(self.nearest, pix, r)
        self.nearest = self.nearest.reshape(self.rows, self.cols)

    def pixels(self, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Flat pixel index and range of each point (rows clipped to the image)."""
        v = np.asarray(points, np.float64) - self.viewpoint
        r = np.linalg.norm(v, axis=1)
        az = np.arctan2(v[:, 1], v[:, 0])
        el = np.arcsin(np.clip(v[:, 2] / np.maximum(r, 1e-12), -1.0, 1.0))
        col = ((az + np.pi) / (2 * np.pi) * self.cols).astype(np.int64) % self.cols
        row = np.clip(((el - self.el0) / self.row_rad).astype(np.int64), 0, self.rows - 1)
        return row * self.cols + col, r

    def nearest_around(self) -> np.ndarray:
        """Nearest return over each pixel and its eight neighbours (azimuth wraps around)."""
        return minimum_filter(self.nearest, size=3, mode=("nearest", "wrap")).ravel()


def compact_clusters(points: np.ndarray, rule: MovingRule, clearance: np.ndarray | None = None) -> np.ndarray:
    """Mask of the points in clusters (linked within rule.link_m) that are small and upright enough to move and,
    given each point's distance to the other cloud (``clearance``), clear of it (median rule.clear_m or more)."""
    out = np.zeros(len(points), bool)
    if len(points) < rule.min_points:
        return out
    pairs = cKDTree(points).query_pairs(rule.link_m, output_type="ndarray")
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(len(points),) * 2)
    label = connected_components(graph, directed=False)[1]
    order = np.argsort(label, kind="stable")
    for members in np.split(order, np.flatnonzero(np.diff(label[order])) + 1):
        if len(members) < rule.min_points:
            continue
        p = points[members]
        lo, hi = p.min(0), p.max(0)
        clear = clearance is None or np.median(clearance[members]) >= rule.clear_m
        if np.hypot(*(hi - lo)[:2]) <= rule.max_extent_m and hi[2] - lo[2] >= rule.min_height_m and clear:
            out[members] = True
    return out


def moving_points(
    p0: np.ndarray, p1: np.ndarray, c0: np.ndarray, c1: np.ndarray, sensor: SensorModel, rule: MovingRule = MovingRule()
) -> tuple[np.ndarray, np.ndarray]:
    """Masks of the points of two clouds in one frame (sensors at c0, c1) that belong to a moving object or lie
    in its shadow."""
    images = (RangeImage(p0, c0, sensor), RangeImage(p1, c1, sensor))
    clouds = (p0, p1)
    moving = []
    for a in (0, 1):
        other = images[1 - a]
        pix, r = other.pixels(clouds[a])
        beyond = other.nearest_around()[pix]
        conflict = np.flatnonzero(np.isfinite(beyond) & (r < beyond - rule.margin_m))
        m = np.zeros(len(clouds[a]), bool)
        if len(conflict) >= rule.min_points:  # fewer conflicts than a cluster needs: no tree to build
            gap = cKDTree(clouds[1 - a]).query(clouds[a][conflict], distance_upper_bound=2 * rule.clear_m)[0]
            m[conflict[compact_clusters(clouds[a][conflict], rule, gap)]] = True  # gap: inf beyond 2 clear_m
        moving.append(m)
    out = []
    for a in (0, 1):
        shadow = np.zeros(len(clouds[a]), bool)
        mover = 1 - a
        if moving[mover].any():
            caster = RangeImage(clouds[mover][moving[mover]], images[mover].viewpoint, sensor)
            pix, r = caster.pixels(clouds[a])
            shadow = r > caster.nearest_around()[pix] + rule.margin_m
        out.append(moving[a] | shadow)
    return out[0], out[1]
