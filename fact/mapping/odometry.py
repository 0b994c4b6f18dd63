"""Lidar odometry for a scan sequence: chained pairwise registration or kiss-icp."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from tqdm import tqdm

from fact.errors import FactError
from fact.geometry import invert, se3_log
from fact.io.scene import Edge, Odometry, Scan
from fact.mapping.deskew import deskew, sweep_twist
from fact.mapping.registration import (
    COARSE,
    COARSE_FIRST_MAX_CORR,
    RegResult,
    crop_range,
    pair_information,
    register,
)
from fact.sensors import SensorModel

OdometryMethod = Literal["icp_p2l", "gicp", "vgicp", "kiss"]
InitGuess = Literal["constant_velocity", "identity"]

# Per-method registration defaults for odometry. The paper's 0.1 m correspondences cannot reach a first
# pair that moved more than ~0.1 m (it starts from identity): 0.5 m still converges at ~1 m per scan.
ODOMETRY_DEFAULTS: dict[str, dict] = {"icp_p2l": {"max_corr": 0.5}}


def deskewed_scan(scan: Scan, twist: np.ndarray) -> Scan:
    """The scan's points in its reference frame (fact.mapping.deskew) by the body twist; without times, itself."""
    if scan.times is None:
        return scan
    return Scan(deskew(scan.points, scan.times, twist), scan.intensity)


def _chained(
    scans: Sequence[Scan],
    sensor: SensorModel | None,
    method: str,
    init: InitGuess,
    bar: tqdm,
    reg_kw: dict,
    coarse: bool,
    dt: np.ndarray | None = None,
) -> tuple[list[np.ndarray], list[RegResult]]:
    """The chained registration; with ``dt`` (s between consecutive scans), each scan with per-point times is
    deskewed first by the constant-velocity prediction (the previous motion over its time), as kiss-icp does."""
    rel, results = [], []
    target = crop_range(scans[0].points, sensor)
    for k in range(1, len(scans)):
        scan = scans[k]
        if dt is not None and rel:
            scan = deskewed_scan(scan, se3_log(rel[-1]) / dt[k - 2])
        source = crop_range(scan.points, sensor)
        guess = rel[-1] if (init == "constant_velocity" and rel) else np.eye(4)
        if coarse:
            wide = {**COARSE, "max_corr": COARSE_FIRST_MAX_CORR} if not rel else COARSE
            guess = register(source, target, guess, "gicp", **wide, information="small_gicp").T
        res = register(source, target, guess, method, **reg_kw)
        if dt is not None and not rel and scan.times is not None:  # no prediction yet: deskew by this motion, again
            twist = se3_log(res.T) / dt[0]
            target = crop_range(deskewed_scan(scans[0], twist).points, sensor)
            source = crop_range(deskewed_scan(scan, twist).points, sensor)
            res = register(source, target, res.T, method, **reg_kw)
        rel.append(res.T)
        results.append(res)
        target = source
        bar.update()
    return rel, results


def _kiss(scans: Sequence[Scan], sensor: SensorModel | None, bar: tqdm, num_threads: int = 2) -> list[np.ndarray]:
    try:
        from kiss_icp.config import KISSConfig
        from kiss_icp.kiss_icp import KissICP
    except ImportError:
        raise FactError("odometry method 'kiss' needs kiss-icp: pip install kiss-icp") from None
    config = KISSConfig()
    config.data.deskew = False  # scans carry no per-point timestamps
    if sensor is not None:
        config.data.max_range, config.data.min_range = sensor.max_range_m, sensor.min_range_m
    config.mapping.voxel_size = config.data.max_range / 100.0
    config.registration.max_num_threads = num_threads
    pipeline = KissICP(config)
    abs_poses = []
    for scan in scans:
        pipeline.register_frame(np.asarray(scan.points, dtype=np.float64), np.zeros(0))
        abs_poses.append(pipeline.last_pose.copy())
        bar.update()
    return [invert(a) @ b for a, b in zip(abs_poses[:-1], abs_poses[1:], strict=True)]


def estimate_odometry(
    scans: Sequence[Scan],
    sensor: SensorModel | None = None,
    method: OdometryMethod = "gicp",
    init: InitGuess = "constant_velocity",
    *,
    start_pose: np.ndarray | None = None,
    progress: bool = True,
    coarse: bool = True,
    times: np.ndarray | None = None,
    **reg_kw,
) -> tuple[np.ndarray, list[RegResult]]:
    """Poses T_world_sensor (poses[0] = start_pose or identity) and one RegResult per consecutive pair.

    Pair (k-1, k) registers scan k into scan k-1 from the previous relative motion ('constant_velocity') or
    identity, refined first by a coarse GICP stage unless ``coarse`` is False; extra keywords go to the
    registration function, over ``ODOMETRY_DEFAULTS``. 'kiss' runs kiss-icp's scan-to-map pipeline (its own
    motion model; ``init`` is ignored) and reports results without quality numbers (NaN) and with the shared
    information model (registration.pair_information). With the scan ``times`` (s), scans that carry per-point
    times are deskewed before they are registered (see deskew_scans for the scans to keep).
    """
    if len(scans) == 0:
        raise FactError("odometry needs at least one scan")
    if method not in ("icp_p2l", "gicp", "vgicp", "kiss"):
        raise FactError(f"unknown odometry method {method!r}; choose 'icp_p2l', 'gicp', 'vgicp' or 'kiss'")
    if init not in ("constant_velocity", "identity"):
        raise FactError(f"unknown initial guess {init!r}; choose 'constant_velocity' or 'identity'")
    total = len(scans) if method == "kiss" else len(scans) - 1
    with tqdm(total=total, desc=f"odometry ({method})", unit="scan", disable=not progress) as bar:
        if method == "kiss":
            rel = _kiss(scans, sensor, bar, **reg_kw)
            nan = float("nan")
            clouds = [crop_range(s.points, sensor) for s in scans]
            results = [RegResult(T, nan, nan, pair_information(clouds[k + 1], clouds[k], T), "kiss")
                       for k, T in enumerate(rel)]  # fmt: skip
        else:
            reg_kw = {**ODOMETRY_DEFAULTS.get(method, {}), **reg_kw}
            dt = None if times is None else np.diff(np.asarray(times, np.float64))
            rel, results = _chained(scans, sensor, method, init, bar, reg_kw, coarse, dt)
    poses = np.empty((len(scans), 4, 4))
    poses[0] = np.eye(4) if start_pose is None else start_pose
    for k, T in enumerate(rel):
        poses[k + 1] = poses[k] @ T
    return poses, results


def deskew_scans(scans: Sequence[Scan], poses: np.ndarray, times: np.ndarray) -> list[Scan]:
    """Each scan deskewed by the body twist its estimated poses imply (fact.mapping.deskew.sweep_twist: the
    motion between its neighbours), as a mapping pipeline hands on its clouds; scans without times unchanged."""
    return [deskewed_scan(s, sweep_twist(poses, times, k)) for k, s in enumerate(scans)]


def make_odometry(method: OdometryMethod = "gicp", **kw) -> Odometry:
    """A callable ``odometry(scans, sensor) -> (poses, edges)`` for importers."""

    def odometry(scans: Sequence[Scan], sensor: SensorModel) -> tuple[np.ndarray, list[Edge]]:
        poses, results = estimate_odometry(scans, sensor, method, **kw)
        return poses, odometry_edges_from(results)

    return odometry


def odometry_edges_from(results: Sequence[RegResult]) -> list[Edge]:
    """Odometry edges (k, k+1) carrying each registration's T and information."""
    return [Edge(k, k + 1, r.T, "odometry", r.information) for k, r in enumerate(results)]
