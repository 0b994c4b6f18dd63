"""Place recognition from the scans alone: Scan Context (Kim and Kim, IROS 2018) proposes loop candidates.

A scan's descriptor is a polar image in its own sensor frame: RINGS rings out to MAX_RANGE_M by SECTORS
sectors of azimuth, each cell the highest point in it (metres above the ground under the sensor, 0 when
empty). Rotating the sensor about z shifts the image's columns, so two scans of one place match after the
right shift, and the shift is their relative yaw. The ring key (each ring's mean) does not change under
yaw: candidates are the nearest ring keys, confirmed by the column-shift distance (the mean cosine distance
of the columns that both scans see, at the best shift). A match must also be unique: clearly closer than
the best scan elsewhere along the drive (a corridor or a row of alike facades looks alike all along).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from fact.io.scene import Scan

RINGS, SECTORS, MAX_RANGE_M = 20, 60, 60.0
GROUND_M = 2.0  # heights are taken above z = -GROUND_M (a sensor ~2 m above the road): never negative
MAX_DISTANCE = 0.35  # column-shift distance of one place (simulated scans; Scan Context on KITTI: 0.1-0.2)
NEAREST = 10  # ring-key neighbours checked per scan
UNIQUE_RATIO = 0.8  # a match's distance over the best elsewhere (Lowe's ratio test)
ELSEWHERE_M = 8.0  # driven this far from the match (by odometry) is another place


@dataclass(frozen=True)
class PlaceMatch:
    """A later scan j that looks like the earlier scan i: T_i_j's yaw and the column-shift distance."""

    i: int
    j: int
    yaw: float  # rad, rotation of scan j's frame in scan i's about z
    distance: float


def scan_context(
    points: np.ndarray, *, rings: int = RINGS, sectors: int = SECTORS, max_range_m: float = MAX_RANGE_M
) -> np.ndarray:
    """(rings, sectors) float32 Scan Context of (N,3) points in their sensor frame."""
    p = np.asarray(points, dtype=np.float64)
    r = np.hypot(p[:, 0], p[:, 1])
    keep = r < max_range_m
    ring = (r[keep] / max_range_m * rings).astype(int)
    sector = ((np.arctan2(p[keep, 1], p[keep, 0]) % (2 * np.pi)) / (2 * np.pi) * sectors).astype(int) % sectors
    desc = np.zeros((rings, sectors))
    np.maximum.at(desc, (ring, sector), np.maximum(p[keep, 2] + GROUND_M, 0.0))
    return desc.astype(np.float32)


def ring_key(desc: np.ndarray) -> np.ndarray:
    """The yaw-invariant part of a descriptor: the mean of each ring."""
    return np.asarray(desc, dtype=np.float64).mean(axis=1)


def shift_distance(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(distance, yaw): the column-shift distance of descriptors a (scan i) and b (scan j), and the yaw of
    j's frame in i's at the best shift. The distance is 1 when no column is seen by both."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    na, nb = np.linalg.norm(a, axis=0), np.linalg.norm(b, axis=0)
    cos = (a / np.where(na > 0, na, 1.0)).T @ (b / np.where(nb > 0, nb, 1.0))  # (C, C): column of a, of b
    n = a.shape[1]
    c = np.arange(n)
    src = (c[None, :] - c[:, None]) % n  # shift s takes b's column c - s to column c
    both = (na > 0)[None, :] & (nb > 0)[src]
    seen = both.sum(axis=1)
    dist = np.where(seen > 0, 1.0 - (cos[c[None, :], src] * both).sum(axis=1) / np.maximum(seen, 1), 1.0)
    s = int(np.argmin(dist))
    yaw = (2 * np.pi * s / n + np.pi) % (2 * np.pi) - np.pi
    return float(dist[s]), float(yaw)


def place_matches(
    descs: Sequence[np.ndarray],
    travelled: np.ndarray,
    min_index_gap: int,
    *,
    max_distance: float = MAX_DISTANCE,
    unique_ratio: float = UNIQUE_RATIO,
    elsewhere_m: float = ELSEWHERE_M,
    nearest: int = NEAREST,
) -> list[PlaceMatch]:
    """For each scan j, the earlier scan i (at least min_index_gap before) that it looks most like, if their
    column-shift distance is within max_distance and below unique_ratio times that of the best rival: a
    scan more than elsewhere_m from both by ``travelled`` (distance driven to each scan, e.g. by odometry).
    Candidates and rivals are the ``nearest`` by ring key; sorted by j."""
    travelled = np.asarray(travelled, dtype=np.float64)
    keys = np.stack([ring_key(d) for d in descs]) if len(descs) else np.zeros((0, 0))
    out = []
    for j in range(min_index_gap, len(descs)):
        key_dist = np.linalg.norm(keys - keys[j], axis=1)
        earlier = np.argsort(key_dist[: j - min_index_gap + 1])[:nearest]
        dist, yaw, i = min((*shift_distance(descs[k], descs[j]), int(k)) for k in earlier)
        if dist > max_distance:
            continue
        far = np.abs(travelled - travelled[i]) > elsewhere_m
        far = np.flatnonzero(far & (np.abs(travelled - travelled[j]) > elsewhere_m))
        rivals = far[np.argsort(key_dist[far])[:nearest]]
        if dist < unique_ratio * min((shift_distance(descs[k], descs[j])[0] for k in rivals), default=1.0):
            out.append(PlaceMatch(i, j, yaw, dist))
    return out


def scan_contexts(scans: Sequence[Scan]) -> list[np.ndarray]:
    """The descriptor of every scan."""
    return [scan_context(s.points) for s in scans]
