"""Scene assembly shared by the importers: frame selection, a user's g2o graph, count checks, the Scene."""

from __future__ import annotations

import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from fact.errors import FactError
from fact.io.deskewing import Deskew, deskew_import
from fact.io.g2o import read_g2o
from fact.io.pointcloud import LazyScans
from fact.io.scene import Edge, Odometry, Scan, Scene, odometry_edges
from fact.sensors import SensorModel


def natural_key(name: str) -> list:
    """Sort key that orders 'scan2' before 'scan10'."""
    return [int(tok) if tok.isdigit() else tok.lower() for tok in re.split(r"(\d+)", name)]


def frame_indices(n: int, first: int = 0, last: int | None = None, step: int = 1) -> range:
    """Indices first, first+step, ... up to ``last`` (inclusive; None = the end) of n frames."""
    if step < 1 or first < 0 or (last is not None and last < first):
        raise FactError(f"bad frame selection first={first} last={last} step={step}")
    sel = range(first, n if last is None else min(last + 1, n), step)
    if len(sel) < 2:
        raise FactError(f"frame selection first={first} last={last} step={step} keeps {len(sel)} of {n} scans (need 2)")
    return sel


def graph_edges(path: str | Path, n_all: int, sel: Sequence[int] | None = None) -> list[Edge]:
    """The edges of a user's g2o pose graph (measured T_i_j and information, lidar frame) over the scans.

    The vertex ids must be consecutive integers (from 0, 1 or any start), one per scan: the k-th id is
    scan k. With ``sel`` (the scans kept of n_all) the graph may cover all scans, and then the edges
    between kept scans are re-indexed into the selection and the others dropped, or just the kept ones.
    An edge between neighbouring scans is odometry, any other a loop closure.
    """
    graph = read_g2o(path)
    ids = sorted(graph.vertices)
    if len(ids) == n_all:
        kept = range(n_all) if sel is None else sel
    elif sel is not None and len(ids) == len(sel):
        kept = range(len(sel))
    else:
        selected = "" if sel is None else f" ({len(sel)} selected)"
        raise FactError(f"{len(ids)} graph vertices for {n_all} scans{selected}", path)
    if ids != list(range(ids[0], ids[0] + len(ids))):
        raise FactError("graph vertex ids are not consecutive integers", path)
    index = {k: i for i, k in enumerate(kept)}  # graph position -> scene scan
    edges, seen = [], set()
    for a, b, T, info in graph.edges:
        if a not in graph.vertices or b not in graph.vertices:
            raise FactError(f"graph edge {a}-{b} names a vertex that is not in the file", path)
        if a == b:
            raise FactError(f"graph edge {a}-{b} joins a vertex to itself", path)
        i, j = index.get(a - ids[0]), index.get(b - ids[0])
        if i is None or j is None:
            continue
        if (pair := frozenset((i, j))) in seen:
            raise FactError(f"the graph has more than one edge between scans {min(i, j)} and {max(i, j)}", path)
        seen.add(pair)
        edges.append(Edge(i, j, T, "odometry" if abs(i - j) == 1 else "loop", info))
    if not edges:
        raise FactError("no graph edges between the scans kept", path)
    return edges


def scene_from_scans(
    scans: Sequence[Scan],
    sensor: SensorModel,
    *,
    poses: np.ndarray | None = None,
    gt_poses: np.ndarray | None = None,
    timestamps: np.ndarray | None = None,
    speeds: np.ndarray | None = None,
    odometry: Odometry | None = None,
    edges: list[Edge] | None = None,
    name: str = "scene",
    meta: dict | None = None,
    deskew: Deskew | None = None,
) -> Scene:
    """A Scene of the scans; estimated poses given, or from ``odometry``; the edges given (a user's pose graph),
    else consecutive odometry edges (the odometry's own when it ran). With ``deskew``, the scans are deskewed by
    their per-point times (fact.io.deskewing) and ``meta["deskewed"]`` is True."""
    if deskew is not None:
        scans, poses, odo_edges = deskew_import(scans, sensor, deskew, poses=poses, timestamps=timestamps,
                                                odometry=odometry)  # fmt: skip
        meta = {**(meta or {}), "deskewed": True}
        edges = edges if edges is not None else odo_edges
    if poses is None:
        if odometry is None:
            raise FactError("no estimated poses: give a poses file or run odometry")
        poses, odo_edges = odometry(scans, sensor)
        edges = odo_edges if edges is None else edges
    elif edges is None:
        edges = odometry_edges(poses)
    scene = Scene(scans, poses, edges, sensor, gt_poses, name, timestamps, meta or {}, speeds)
    scene.validate()
    return scene


def scene_from_files(files: Sequence[Path], sensor: SensorModel, **kw) -> Scene:
    """scene_from_scans over scan files read lazily (fact.io.pointcloud.LazyScans, per-point times from the
    ``timestamps`` when given)."""
    return scene_from_scans(LazyScans(files, stamps=kw.get("timestamps")), sensor, **kw)


def check_count(n: int, n_scans: int, path: str | Path, what: str = "poses") -> None:
    """Refuse a poses (or times) file whose entry count differs from the scan count."""
    if n != n_scans:
        raise FactError(f"{n} {what} for {n_scans} scans", path)
