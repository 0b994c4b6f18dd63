"""The map overview: every scan voxel-downsampled once, in its own sensor frame, cached in SCENE/.factviz_cache/.

Neighbouring scans see the same surfaces, so ``share_voxels`` then keeps each world voxel in one scan
only (at the poses of the moment): a quarter of the points to draw, still one node per scan to move.

Levels of detail for maps too big to draw whole (a sequence of thousands of scans): ``map_level`` draws the
whole map at the voxel whose shared point count fits MAP_POINTS (surfaces: the count falls with the voxel's
square), and ``detail_level`` picks the scans near the camera's focus, drawn at the fine voxel beside it in
the rest of the browser's budget (BROWSER_POINTS, `factviz --points`).
"""

from __future__ import annotations

import hashlib
import os
import time
from collections.abc import Sequence
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fact.io.scene import Scan
from factviz.draw import voxel_downsample, voxel_keys
from factviz.review import CACHE_DIR

OVERVIEW_VOXEL_M = 0.4
BROWSER_POINTS = 2_000_000  # the map's points in the browser at most (factviz --points)
MAP_SHARE = 0.75  # of them the whole map's level; the rest for the fine scans near the focus
MAP_POINTS = int(BROWSER_POINTS * MAP_SHARE)
DETAIL_POINTS = BROWSER_POINTS - MAP_POINTS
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
    scans = os.path.join(root, "scans")
    stats = [os.stat(os.path.join(scans, f"{i:06d}.bin")) for i in range(n)]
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
            points, extra = _load(path)
            if np.array_equal(extra["fingerprint"], fp):
                return Overview(points, voxel_m)
        except (OSError, ValueError, KeyError):
            pass  # unreadable cache: rebuild it
    ov = build_overview(scans, voxel_m)
    try:
        _save(path, ov.points, fingerprint=fp)
    except OSError:
        pass  # a read-only scene folder: no cache
    return ov


def _save(path: Path, points: list[np.ndarray], **extra) -> None:
    """Per-scan points (and extra arrays) written atomically: the points in a .npy of their own beside ``path``
    (read memory-mapped: a sequence's fine scans are hundreds of MB, of which a view reads the scans near it),
    ``path`` (npz) their offsets, the extras and the .npy's name, replaced last."""
    path.parent.mkdir(exist_ok=True)
    data = path.with_name(f"{path.stem}.{os.getpid()}-{time.time_ns()}.npy")
    np.save(data, np.concatenate(points) if points else np.zeros((0, 3), np.float32))
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    np.savez(tmp, offsets=np.r_[0, np.cumsum([len(p) for p in points])], points_file=np.array(data.name), **extra)
    os.replace(tmp, path)
    for old in path.parent.glob(f"{path.stem}.*.npy"):  # earlier points (a process reading them keeps its map)
        if old != data:
            old.unlink(missing_ok=True)


def _load(path: Path) -> tuple[list[np.ndarray], dict[str, np.ndarray]]:
    """What _save wrote: the per-scan points (views of the memory-mapped .npy) and the extras."""
    with np.load(path) as z:
        extra = {k: z[k] for k in z.files}
    points = np.load(path.parent / str(extra.pop("points_file")), mmap_mode="r")
    return np.split(points, extra.pop("offsets")[1:-1]), extra


def share_voxels(overview: Overview, poses: np.ndarray, voxel_m: float | None = None) -> Overview:
    """Each scan's points minus those in a world voxel an earlier scan already has (at these poses)."""
    voxel_m = overview.voxel_m if voxel_m is None else voxel_m
    if voxel_m <= 0 or len(overview) == 0 or n_points(overview) == 0:
        return overview
    cells = [np.floor((p.astype(np.float64) @ T[:3, :3].T + T[:3, 3]) / voxel_m).astype(np.int64)
             for p, T in zip(overview.points, poses)]  # fmt: skip
    keys = voxel_keys(cells)
    keep = np.zeros(len(keys), bool)
    keep[np.unique(keys, return_index=True)[1]] = True  # the first point, i.e. the earliest scan, of each voxel
    bounds = np.cumsum([0] + [len(p) for p in overview.points])
    return Overview([p[keep[a:b]] for p, a, b in zip(overview.points, bounds[:-1], bounds[1:])], voxel_m)


def n_points(overview: Overview) -> int:
    return sum(len(p) for p in overview.points)


def map_level(fine: Overview, poses: np.ndarray, budget: int = MAP_POINTS) -> Overview:
    """The whole map's level: the fine overview shared when it fits ``budget`` points, else shared at the voxel
    that fits, chosen from the count at PROBE_VOXEL_M (a shared count falls with the voxel's square), which a
    sample of the points finds (a voxel that big holds many fine points)."""
    total = n_points(fine)
    if total <= 4 * budget:
        shared = share_voxels(fine, poses)
        if n_points(shared) <= budget:
            return shared
    sample = Overview([p[:: max(1, total // (4 * budget))] for p in fine.points], fine.voxel_m)
    count = n_points(share_voxels(sample, poses, PROBE_VOXEL_M))
    want = float(np.ceil(PROBE_VOXEL_M * np.sqrt(count / budget) * 1.05 * 10.0) / 10.0)  # to 0.1 m, 5 % margin
    want = max(want, round(fine.voxel_m * 1.2, 1))
    while True:  # the count falls as the voxel grows: one or two rounds
        shared = share_voxels(fine, poses, want)
        if n_points(shared) <= budget:
            return shared
        want = round(want * 1.2, 1)


def load_map_level(root: str | Path | None, fine: Overview, poses: np.ndarray, budget: int = MAP_POINTS) -> Overview:
    """map_level, cached in the scene folder for these scans and poses (a big map's takes seconds)."""
    if root is None or n_points(fine) <= 4 * budget:
        return map_level(fine, poses, budget)
    root = Path(root)
    try:
        fp = _fingerprint(root, len(fine))
    except OSError:
        return map_level(fine, poses, budget)
    h = hashlib.sha1(fp.tobytes())
    for a in (np.ascontiguousarray(poses, np.float64), np.array([budget, fine.voxel_m, n_points(fine)])):
        h.update(a.tobytes())
    path = root / CACHE_DIR / f"map_{h.hexdigest()[:16]}.npz"
    if path.is_file():
        try:
            points, extra = _load(path)
            return Overview(points, float(extra["voxel_m"]))
        except (OSError, ValueError, KeyError):
            pass  # unreadable: build it again
    level = map_level(fine, poses, budget)
    try:
        for old in path.parent.glob("map_*.np[yz]"):  # the level of other poses: not needed again
            old.unlink(missing_ok=True)
        _save(path, level.points, voxel_m=level.voxel_m)
    except OSError:
        pass  # a read-only scene folder: no cache
    return level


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
