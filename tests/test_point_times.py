"""Per-point times from PCD, PLY and PointCloud2 time fields, and deskewing at import (--deskew): known answers."""

from __future__ import annotations

import struct

import numpy as np
import pytest
from rosbag_fixture import T0_NS, cloud_msg, drive_messages, make_drive, seconds, write_bag

from fact.errors import FactError
from fact.geometry import from_xyz_rpy
from fact.io.deskewing import NO_TIMES, DeskewedScans
from fact.io.folder import import_folder
from fact.io.importers import get_importer
from fact.io.kitti_poses import write_kitti_poses
from fact.io.point_times import point_times
from fact.io.pointcloud import read_scan, write_points
from fact.io.rosbag import decode_cloud, import_rosbag
from fact.io.scene import load_scene, save_scene
from fact.io.tum import write_tum
from fact.mapping.odometry import deskew_scans

EPOCH = 1_700_000_000.0  # an absolute stamp, s


# ---------------------------------------------------------------- the conversion rule


def test_integers_are_nanoseconds_kept_from_a_known_stamp_else_centred():
    t = np.array([0, 50_000_000, 99_000_000], np.uint32)  # Ouster t: ns from the sweep start
    assert point_times(t, stamp=EPOCH).dtype == np.float32
    np.testing.assert_allclose(point_times(t, stamp=EPOCH), [0.0, 0.05, 0.099], rtol=0, atol=1e-8)
    np.testing.assert_allclose(point_times(t), [-0.0495, 0.0005, 0.0495], rtol=0, atol=1e-8)  # mid-sweep: 49.5 ms
    np.testing.assert_allclose(point_times(np.array([-50, 0, 20], np.int32) * 10**6), [-0.05, 0, 0.02], atol=1e-8)


def test_floats_are_seconds_absolute_ones_less_the_stamp_or_median():
    rel = np.array([-0.05, 0.0, 0.02], np.float32)  # relative: as given, stamp or not
    assert np.array_equal(point_times(rel), rel) and np.array_equal(point_times(rel, 3.0), rel)
    absolute = EPOCH + np.array([0.0, 0.01, 0.03])
    np.testing.assert_allclose(point_times(absolute, EPOCH + 0.015), [-0.015, -0.005, 0.015], rtol=0, atol=1e-6)
    np.testing.assert_allclose(point_times(absolute), [-0.01, 0.0, 0.02], rtol=0, atol=1e-6)
    ns = np.array([1_700_000_000_000_000_000, 1_700_000_000_010_000_000], np.uint64)  # absolute ns
    np.testing.assert_allclose(point_times(ns, EPOCH), [0.0, 0.01], rtol=0, atol=1e-6)


def test_conversion_errors_name_the_file():
    with pytest.raises(FactError, match=r"scan.pcd: point times \(field 't'\) are not all finite \(1 of 3\)"):
        point_times(np.array([0.0, np.nan, 0.1]), path="scan.pcd", field="t")
    with pytest.raises(FactError, match="absolute stamps in float32, 128 s apart at 1700000000 s: too coarse"):
        point_times(np.full(3, EPOCH, np.float32), path="scan.pcd")
    with pytest.raises(FactError, match="reach 1.7e\\+09 s from the scan's time .* on one clock"):
        point_times(EPOCH + np.array([0.0, 0.01]), stamp=12.0, path="scan.pcd")


# ---------------------------------------------------------------- PCD and PLY


def _lzf_literals(data: bytes) -> bytes:
    """A valid LZF stream of literal runs only (up to 32 bytes each)."""
    return b"".join(bytes([len(c) - 1]) + c for c in (data[k : k + 32] for k in range(0, len(data), 32)))


def write_compressed_pcd(path, points: np.ndarray, name: str, values: np.ndarray) -> None:
    """A PCL binary_compressed PCD of float32 x, y, z and one extra field (column-major, then LZF)."""
    kind = {"u": "U", "i": "I", "f": "F"}[values.dtype.kind]
    head = (f"VERSION 0.7\nFIELDS x y z {name}\nSIZE 4 4 4 {values.dtype.itemsize}\nTYPE F F F {kind}\n"
            f"COUNT 1 1 1 1\nWIDTH {len(points)}\nHEIGHT 1\nPOINTS {len(points)}\nDATA binary_compressed\n")  # fmt: skip
    raw = b"".join(np.ascontiguousarray(points[:, k], "<f4").tobytes() for k in range(3))
    raw += values.astype(values.dtype.newbyteorder("<")).tobytes()
    packed = _lzf_literals(raw)
    path.write_bytes(head.encode() + struct.pack("<II", len(packed), len(raw)) + packed)


def _cloud(n=40, seed=0):
    rng = np.random.default_rng(seed)
    pts = rng.uniform(-20, 20, (n, 3)).astype(np.float32)
    pts[7] = 0  # a beam without a return: dropped with its time
    ns = np.sort(rng.integers(0, 100_000_000, n)).astype(np.uint32)
    ns[0], ns[-1] = 1_000_000, 99_000_000  # range 1..99 ms: the sweep's middle is 50 ms
    return pts, ns


CASES = [("pcd", "ascii"), ("pcd", "binary"), ("pcd", "binary_compressed"), ("ply", "ascii"), ("ply", "binary")]


@pytest.mark.parametrize("ext, mode", CASES)
def test_t_uint32_nanoseconds_read_back_as_seconds(tmp_path, ext, mode):
    pts, ns = _cloud()
    path = tmp_path / f"scan.{ext}"
    if mode == "binary_compressed":
        write_compressed_pcd(path, pts, "t", ns)
    else:
        write_points(path, pts, binary=mode == "binary", fields={"t": ns})
    keep = np.arange(len(pts)) != 7
    scan = read_scan(path, stamp=EPOCH)  # a known stamp: the offsets as given
    assert scan.times.dtype == np.float32 and np.array_equal(scan.points, pts[keep])
    np.testing.assert_allclose(scan.times, ns[keep] * 1e-9, rtol=0, atol=1e-8)
    np.testing.assert_allclose(read_scan(path).times, ns[keep] * 1e-9 - 0.05, rtol=0, atol=1e-8)


@pytest.mark.parametrize("ext, mode", CASES)
def test_time_float_seconds_read_back(tmp_path, ext, mode):
    pts, ns = _cloud(seed=1)
    secs = (ns * 1e-9 - 0.05).astype(np.float32)  # Velodyne-style: float seconds about the scan's time
    path = tmp_path / f"scan.{ext}"
    if mode == "binary_compressed":
        write_compressed_pcd(path, pts, "time", secs)
    else:
        write_points(path, pts, binary=mode == "binary", fields={"time": secs, "ring": np.zeros(40, np.uint16)})
    keep = np.arange(len(pts)) != 7
    assert np.array_equal(read_scan(path).times, secs[keep]) and np.array_equal(read_scan(path, 5.0).times, secs[keep])


@pytest.mark.parametrize("ext", ["pcd", "ply"])
def test_absolute_timestamps_less_the_scan_stamp(tmp_path, ext):
    pts, ns = _cloud(seed=2)
    path = tmp_path / f"scan.{ext}"
    write_points(path, pts, fields={"timestamp": EPOCH + ns * 1e-9})  # Hesai: float64 epoch seconds
    keep = np.arange(len(pts)) != 7
    np.testing.assert_allclose(read_scan(path, EPOCH + 0.04).times, ns[keep] * 1e-9 - 0.04, rtol=0, atol=1e-6)
    median = np.median(ns[keep] * 1e-9)
    np.testing.assert_allclose(read_scan(path).times, ns[keep] * 1e-9 - median, rtol=0, atol=1e-6)


def test_offset_time_and_no_time_field(tmp_path):
    pts, ns = _cloud(seed=3)
    write_points(tmp_path / "livox.pcd", pts, fields={"offset_time": ns})
    np.testing.assert_allclose(read_scan(tmp_path / "livox.pcd", 1.0).times, ns[np.arange(40) != 7] * 1e-9, atol=1e-8)
    write_points(tmp_path / "plain.ply", pts, fields={"ring": ns.astype(np.uint16)})
    write_points(tmp_path / "plain.bin", pts)
    assert read_scan(tmp_path / "plain.ply").times is None and read_scan(tmp_path / "plain.bin").times is None
    with pytest.raises(FactError, match="extra fields can only be written to .ply or .pcd"):
        write_points(tmp_path / "x.bin", pts, fields={"t": ns})


def test_non_finite_times_name_the_file(tmp_path):
    pts, ns = _cloud(seed=4)
    secs = ns * 1e-9
    secs[3] = np.inf
    write_points(tmp_path / "bad.pcd", pts, fields={"time": secs})
    with pytest.raises(FactError, match=r"bad.pcd: point times \(field 'time'\) are not all finite \(1 of 39\)"):
        read_scan(tmp_path / "bad.pcd")


# ---------------------------------------------------------------- ROS PointCloud2


def _store():
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_HUMBLE)


def test_bag_clouds_carry_their_t_field(tmp_path):
    drive = make_drive(n=3)  # fields include t: float64 seconds from the header stamp
    bag = write_bag(tmp_path / "drive.bag", "ros1", lambda s: drive_messages(s, drive))
    scene = import_rosbag(bag, odom_topic="/odom")
    for scan, rec in zip(scene.scans, drive.raw, strict=True):
        rec = rec.reshape(-1)
        xyz = np.stack([rec[c] for c in "xyz"], axis=1)
        keep = np.isfinite(xyz).all(axis=1) & (xyz != 0).any(axis=1)
        assert scan.times.dtype == np.float32 and np.array_equal(scan.times, rec["t"][keep].astype(np.float32))


def test_decode_uint32_t_and_absolute_timestamp():
    ns = np.array([0, 25_000_000, 99_000_000], np.uint32)
    rec = np.zeros((1, 3), np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", "<u4")]))
    rec["x"], rec["t"] = [1, 2, 3], ns
    scan = decode_cloud(cloud_msg(_store(), T0_NS, rec, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("t", 12, 6)]), "/os")
    np.testing.assert_allclose(scan.times, [0.0, 0.025, 0.099], rtol=0, atol=1e-8)  # from the stamp, as given
    rec = np.zeros((1, 3), np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("timestamp", "<f8")]))
    rec["x"], rec["timestamp"] = [1, 2, 3], seconds(T0_NS) + np.array([-0.05, 0.0, 0.04])
    msg = cloud_msg(_store(), T0_NS, rec, [("x", 0, 7), ("y", 4, 7), ("z", 8, 7), ("timestamp", 12, 8)])
    np.testing.assert_allclose(decode_cloud(msg, "/hesai").times, [-0.05, 0.0, 0.04], rtol=0, atol=1e-6)


def test_bag_with_non_finite_times_names_the_bag(tmp_path):
    drive = make_drive(n=3)
    row = drive.raw[1][0]
    k = next(k for k in range(row.size) if np.isfinite([row[k][c] for c in "xyz"]).all() and row[k]["x"] != 0)
    row["t"][k] = np.nan
    bag = write_bag(tmp_path / "nan.bag", "ros1", lambda s: drive_messages(s, drive))
    with pytest.raises(FactError, match=r"nan.bag: PointCloud2 on /points \(stamp .*\): point times \(field 't'\) "
                                        r"are not all finite \(1 of \d+\)"):  # fmt: skip
        import_rosbag(bag, odom_topic="/odom")


# ---------------------------------------------------------------- --deskew on a drive past two walls

V, N_SCANS, PERIOD = 10.0, 5, 0.1  # m/s along x, scans, s per sweep (10 Hz)


def walls() -> np.ndarray:
    """World points on a wall ahead (x = 20) and one behind (x = -20), y symmetric about the path (no point
    straight behind, where the sweep starts and ends)."""
    z = np.linspace(-1.0, 2.0, 4)
    ahead = np.array([(20.0, y, h) for y in np.linspace(-6, 6, 13) for h in z])
    behind = np.array([(-20.0, y, h) for y in np.linspace(-6, 6, 12) for h in z])
    return np.concatenate([ahead, behind])


def sweep(k: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Scan k of the drive: raw points (each in the sensor frame of its firing), their times tau (s from the scan
    time, by azimuth: 0 facing forward, +-0.05 s behind) and the deskewed points by hand (the walls seen from the
    scan time's pose: the sensor moves by V tau along x between the scan time and a firing)."""
    W, x_k = walls(), V * k * PERIOD
    tau = np.arctan2(W[:, 1], W[:, 0] - x_k) / (2 * np.pi) * PERIOD
    raw = W - np.stack([x_k + V * tau, 0 * tau, 0 * tau], axis=1)
    return raw.astype(np.float32), tau, (W - [x_k, 0.0, 0.0]).astype(np.float32)


def poses() -> np.ndarray:
    return np.stack([from_xyz_rpy(V * k * PERIOD, 0, 0, 0, 0, 0) for k in range(N_SCANS)])


@pytest.fixture
def ouster_drive(tmp_path):
    """The drive as PCD scans with Ouster's t (uint32 ns from the sweep start) and KITTI poses (no stamps)."""
    (tmp_path / "scans").mkdir()
    for k in range(N_SCANS):
        raw, tau, _ = sweep(k)
        t_ns = np.round((tau + PERIOD / 2) * 1e9).astype(np.uint32)
        write_points(tmp_path / "scans" / f"{k:03d}.pcd", raw, fields={"t": t_ns})
    write_kitti_poses(tmp_path / "poses.txt", poses())
    return tmp_path


def _assert_deskewed(scans):
    for k, scan in enumerate(scans):
        raw, _, want = sweep(k)
        ahead = want[:, 0] > 0  # the wall ahead
        assert np.ptp(raw[ahead, 0]) > 0.05 and np.ptp(raw[~ahead, 0]) > 0.5  # raw: bent by the motion in the sweep
        np.testing.assert_allclose(scan.points, want, rtol=0, atol=1e-4)
        assert np.ptp(scan.points[ahead, 0]) < 1e-4 and np.ptp(scan.points[~ahead, 0]) < 1e-4  # straight again


def test_folder_deskew_with_kitti_poses(ouster_drive, tmp_path):
    root = ouster_drive
    scene = get_importer("folder").read_scene(root / "scans", poses=root / "poses.txt", pose_format="kitti",
                                              sensor="hdl64", deskew=deskew_scans)  # fmt: skip
    assert scene.meta["deskewed"] is True and isinstance(scene.scans, DeskewedScans)  # lazy: deskewed when read
    _assert_deskewed(scene.scans)
    assert all(s.times is None for s in scene.scans)
    np.testing.assert_allclose(scene.poses, poses(), rtol=0, atol=1e-12)
    _assert_deskewed(load_scene(save_scene(scene, tmp_path / "scene")).scans)
    assert load_scene(tmp_path / "scene").meta["deskewed"] is True
    raw = import_folder(root / "scans", root / "poses.txt", sensor="hdl64")  # without --deskew: as recorded
    assert "deskewed" not in raw.meta and np.array_equal(raw.scans[2].points, sweep(2)[0])


def test_folder_deskew_with_tum_stamps_and_absolute_times(tmp_path):
    """PLY scans with Hesai's absolute timestamp (float64 s) and a TUM trajectory: the stamps give the times (not
    the sensor's rate: hdl32 spins at 20 Hz)."""
    (tmp_path / "scans").mkdir()
    stamps = EPOCH + PERIOD * np.arange(N_SCANS)
    for k in range(N_SCANS):
        raw, tau, _ = sweep(k)
        write_points(tmp_path / "scans" / f"{k}.ply", raw, fields={"timestamp": stamps[k] + tau})
    write_tum(tmp_path / "traj.tum", stamps, poses())
    scene = import_folder(tmp_path / "scans", tmp_path / "traj.tum", "tum", sensor="hdl32", deskew=deskew_scans)
    _assert_deskewed(scene.scans)


def test_cli_import_folder_deskew(ouster_drive, tmp_path):
    from fact.cli import app
    from fact.cliutil import run_app

    root, out = ouster_drive, tmp_path / "scene"
    argv = ["import", "folder", str(root / "scans"), "--poses", str(root / "poses.txt"), "--sensor", "hdl64"]
    assert run_app(app, "fact", [*argv, "--out", str(out), "--deskew"]) == 0
    scene = load_scene(out)
    assert scene.meta["deskewed"] is True
    _assert_deskewed(scene.scans)


def test_rosbag_deskew_runs_the_odometry_twice(tmp_path):
    """Without poses: odometry on the raw clouds, deskew by its poses, odometry on those; the scene keeps the raw
    clouds deskewed by the second run's poses."""
    drive = make_drive(n=4)
    calls = []

    def odometry(scans, sensor):
        calls.append([s.points.copy() for s in scans])
        motion = drive.body if len(calls) == 1 else drive.body @ from_xyz_rpy(0.1, 0, 0, 0, 0, 0.01)
        return motion, []

    bag = write_bag(tmp_path / "drive.bag", "ros1", lambda s: drive_messages(s, drive))
    raw = import_rosbag(bag, odom_topic="/odom")
    scene = import_rosbag(bag, odometry=odometry, deskew=deskew_scans)
    stamps = np.array([seconds(ns) for ns in drive.stamps_ns])
    first = deskew_scans(raw.scans, drive.body, stamps)
    assert len(calls) == 2 and all(np.array_equal(a, s.points) for a, s in zip(calls[0], raw.scans, strict=True))
    assert all(np.array_equal(a, s.points) for a, s in zip(calls[1], first, strict=True))
    second = deskew_scans(raw.scans, scene.poses, stamps)
    assert all(np.array_equal(a.points, b.points) for a, b in zip(scene.scans, second, strict=True))
    assert not np.array_equal(scene.scans[1].points, raw.scans[1].points) and scene.meta["deskewed"] is True


# ---------------------------------------------------------------- --deskew errors


def test_deskew_errors(ouster_drive, tmp_path):
    (tmp_path / "bins").mkdir()
    for k in range(3):
        write_points(tmp_path / "bins" / f"{k}.bin", sweep(k)[0])
    write_kitti_poses(tmp_path / "three.txt", poses()[:3])
    with pytest.raises(FactError, match=NO_TIMES):
        import_folder(tmp_path / "bins", tmp_path / "three.txt", deskew=deskew_scans)
    assert import_folder(tmp_path / "bins", tmp_path / "three.txt").meta.get("deskewed") is None
    with pytest.raises(FactError, match="KITTI velodyne .bin scans have no per-point times: nothing to deskew"):
        get_importer("kitti").read_scene(tmp_path, deskew=True)
    write_tum(tmp_path / "same.tum", np.array([1.0, 1.0, 1.1, 1.2, 1.3]), poses())
    with pytest.raises(FactError, match=r"deskewing needs increasing scan times \(scans 0 and 1: 1.0 and 1.0 s\)"):
        import_folder(ouster_drive / "scans", tmp_path / "same.tum", "tum", deskew=deskew_scans)
    with pytest.raises(TypeError, match="deskew must be the deskewing function"):
        import_folder(ouster_drive / "scans", ouster_drive / "poses.txt", deskew=True)
