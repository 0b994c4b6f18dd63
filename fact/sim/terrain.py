"""Uneven ground: an analytic height field z(x, y) and its mesh near the streets."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from fact.sim.props import MeshBuilder

ASPHALT = 0.12
VERGE = 0.3


class Terrain:
    """Ground height: a gentle grade, long swells and small bumps, deterministic from a seed."""

    def __init__(self, seed: int, *, swell_m: float = 0.4, bump_m: float = 0.03, grade: float = 0.005):
        rng = np.random.default_rng([seed, 7])
        self.grade = grade * np.array([np.cos(a := rng.uniform(0, 2 * np.pi)), np.sin(a)])
        self._waves = [
            self._make_waves(rng, 6, (80.0, 300.0), swell_m),
            self._make_waves(rng, 8, (3.0, 12.0), bump_m),
        ]

    @staticmethod
    def _make_waves(rng: np.random.Generator, n: int, wavelengths: tuple[float, float], amplitude: float):
        phi = rng.uniform(0, 2 * np.pi, n)
        k = 2 * np.pi / rng.uniform(*wavelengths, n)
        dirs = np.stack([np.cos(phi), np.sin(phi)], 1) * k[:, None]
        return dirs, rng.uniform(0, 2 * np.pi, n), amplitude / np.sqrt(n / 2) * rng.uniform(0.5, 1.0, n)

    def height(self, xy: np.ndarray) -> np.ndarray:
        """Ground height (m) at (N,2) points."""
        xy = np.asarray(xy, dtype=np.float64).reshape(-1, 2)
        z = xy @ self.grade
        for dirs, phase, amp in self._waves:
            z = z + np.sin(xy @ dirs.T + phase) @ amp
        return z


def ground_mesh(
    mb: MeshBuilder,
    terrain: Terrain,
    clearance: Callable[[np.ndarray], np.ndarray],
    lo: np.ndarray,
    hi: np.ndarray,
    *,
    cell_m: float = 2.5,
    extent_m: float = 80.0,
) -> None:
    """Grid of the height field over [lo, hi], kept within extent_m of a street; asphalt on the roads."""
    nx, ny = (np.ceil((np.asarray(hi) - lo) / cell_m).astype(int) + 1).tolist()
    gx, gy = lo[0] + cell_m * np.arange(nx + 1), lo[1] + cell_m * np.arange(ny + 1)
    X, Y = np.meshgrid(gx, gy, indexing="ij")
    centres = np.stack([X[:-1, :-1].ravel(), Y[:-1, :-1].ravel()], 1) + cell_m / 2
    c = clearance(centres)
    keep = c < extent_m
    i, j = np.unravel_index(np.flatnonzero(keep), (nx, ny))
    a = i * (ny + 1) + j
    b, d, e = a + (ny + 1), a + 1, a + ny + 2
    faces = np.concatenate([np.stack([a, b, e], 1), np.stack([a, e, d], 1)])
    road = np.tile(c[keep] < 0.0, 2)
    used, faces = np.unique(faces, return_inverse=True)
    faces = faces.reshape(-1, 3)
    xy = np.stack([X.ravel()[used], Y.ravel()[used]], 1)
    v = np.concatenate([xy, terrain.height(xy)[:, None]], 1)
    # Two parts so each gets its own reflectivity; face order inside each part is kept.
    mb.add(v, faces[road], ASPHALT)
    mb.add(v, faces[~road], VERGE)
