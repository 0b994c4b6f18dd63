"""The map overview: every scan voxel-downsampled once, in its own sensor frame, cached in SCENE/.factviz_cache/.

Neighbouring scans see the same surfaces, so ``share_voxels`` then keeps each world voxel in one scan
only (at the poses of the moment): a quarter of the points to draw, still one node per scan to move.

Levels of detail for maps too big to draw whole (a sequence of thousands of scans): ``map_level`` draws the
whole map at the voxel whose shared point count fits MAP_POINTS (surfaces: the count falls with the voxel's
square), and ``detail_scans`` picks the scans near the camera's focus, drawn at the fine voxel beside it
within DETAIL_POINTS; the browser holds under MAP_POINTS + DETAIL_POINTS.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fact.io.scene import Scan
from factviz.draw import voxel_downsample

CACHE_DIR = ".factviz_cache"
OVERVIEW_VOXEL_M = 0.4
MAP_POINTS = 1_500_000  # the whole map's points in the browser
DETAIL_POINTS = 400_000  # the fine points near the focus beside them
DETAIL_RADIUS_M = 45.0  # scans this near the focus are drawn fine (nearest first, within DETAIL_POINTS)
PROBE_VOXEL_M = 2.0  # a big map's shared count is measured at this voxel to choose its level


@dataclass
class Overview:
    """Downsampled scans (float32, sensor frame), one array per scan."""

    points: list[np.ndarray]
    voxel_m: float

    def __len__(self) -> int:
        return len(self.points)


def _cache_path(root: Path, voxel_m: float) -> Path:
    return root / CACHE_DIR / f"overview_{voxel_m:.3f}.npz"


def _fingerprint(root: Path, n: int) -> np.ndarray:
    """Sizes and modification times of the scan files (a changed scan invalidates the cache)."""
    stats = [os.stat(root / "scans" / f"{i:06d}.bin") for i in range(n)]
    return np.array([(s.st_size, s.st_mtime_ns) for s in stats], np.int64).reshape(-1, 2)


def build_overview(scans: Sequence[Scan], voxel_m: float = OVERVIEW_VOXEL_M, workers: int = 2) -> Overview:
    """Downsample every scan (threads over the scans)."""

    def one(i: int) -> np.ndarray:
        pts = scans[i].points
        return np.ascontiguousarray(pts[voxel_downsample(pts, voxel_m), :3], np.float32)

    with ThreadPoolExecutor(max(1, workers)) as ex:
        return Overview(list(ex.map(one, range(len(scans)))), voxel_m)


def load_overview(root: str | Path | None, scans: Sequence[Scan], voxel_m: float = OVERVIEW_VOXEL_M) -> Overview:
    """The overview of a scene folder, from its cache when the scans are unchanged; built and cached otherwise."""
    if root is None:
        return build_overview(scans, voxel_m)
    root = Path(root)
    path = _cache_path(root, voxel_m)
    try:
        fp = _fingerprint(root, len(scans))
    except OSError:  # not a native scene folder layout: no cache
        return build_overview(scans, voxel_m)
    if path.is_file():
        try:
            with np.load(path) as z:
                if np.array_equal(z["fingerprint"], fp):
                    return Overview(np.split(z["points"], z["offsets"][1:-1]), voxel_m)
        except (OSError, ValueError, KeyError):
            pass  # unreadable cache: rebuild it
    ov = build_overview(scans, voxel_m)
    offsets = np.r_[0, np.cumsum([len(p) for p in ov.points])]
    path.parent.mkdir(exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    np.savez(tmp, points=np.concatenate(ov.points) if ov.points else np.zeros((0, 3), np.float32),
             offsets=offsets, fingerprint=fp)  # fmt: skip
    os.replace(tmp, path)
    return ov


def share_voxels(overview: Overview, poses: np.ndarray, voxel_m: float | None = None) -> Overview:
    """Each scan's points minus those in a world voxel an earlier scan already has (at these poses)."""
    voxel_m = overview.voxel_m if voxel_m is None else voxel_m
    if voxel_m <= 0 or len(overview) == 0:
        return overview
    world = np.concatenate([p.astype(np.float64) @ T[:3, :3].T + T[:3, 3] for p, T in zip(overview.points, poses)])
    cells = np.floor(world / voxel_m).astype(np.int64)
    cells -= cells.min(0)
    dims = cells.max(0) + 1
    keys = (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]
    keep = np.zeros(len(keys), bool)
    keep[np.unique(keys, return_index=True)[1]] = True  # the first point, i.e. the earliest scan, of each voxel
    bounds = np.cumsum([0] + [len(p) for p in overview.points])
    return Overview([p[keep[a:b]] for p, a, b in zip(overview.points, bounds[:-1], bounds[1:])], voxel_m)


def coarser(overview: Overview, voxel_m: float) -> Overview:
    """Each scan of an overview downsampled further, to a bigger voxel (in its own frame)."""
    return Overview([p[voxel_downsample(p, voxel_m)] for p in overview.points], voxel_m)


def n_points(overview: Overview) -> int:
    return sum(len(p) for p in overview.points)


def map_level(fine: Overview, poses: np.ndarray, budget: int = MAP_POINTS) -> Overview:
    """The whole map's level: the fine overview shared when it fits ``budget`` points, else shared at the voxel
    that fits, chosen from the count at PROBE_VOXEL_M (a shared count falls with the voxel's square)."""
    if n_points(fine) <= 4 * budget:
        shared = share_voxels(fine, poses)
        if n_points(shared) <= budget:
            return shared
    voxel = max(fine.voxel_m, PROBE_VOXEL_M)
    level = coarser(fine, voxel)
    count = n_points(share_voxels(level, poses))
    want = float(np.ceil(voxel * np.sqrt(count / budget) * 1.05 * 10.0) / 10.0)  # to 0.1 m, a margin of 5 %
    want = max(want, round(fine.voxel_m * 1.2, 1))
    while True:  # the count falls as the voxel grows: one or two rounds
        shared = share_voxels(level if want >= voxel else coarser(fine, want), poses, want)
        if n_points(shared) <= budget:
            return shared
        want = round(want * 1.2, 1)


def detail_level(fine: Overview, poses: np.ndarray, focus: np.ndarray, budget: int = DETAIL_POINTS,
                 radius_m: float = DETAIL_RADIUS_M) -> tuple[list[int], list[np.ndarray]]:  # fmt: skip
    """The scans drawn fine around ``focus`` (world xyz) and their points: those within radius_m of it, nearest
    first, sharing voxels among themselves (the nearer scan keeps a voxel), while they fit ``budget`` points."""
    d = np.linalg.norm(poses[:, :2, 3] - np.asarray(focus, np.float64)[:2], axis=1)
    near = [int(k) for k in np.argsort(d, kind="stable") if d[k] <= radius_m]
    if not near:
        return [], []
    shared = share_voxels(Overview([fine.points[k] for k in near], fine.voxel_m), poses[near]).points
    n = int(np.searchsorted(np.cumsum([len(p) for p in shared]), budget, side="right"))
    return near[:n], shared[:n]
