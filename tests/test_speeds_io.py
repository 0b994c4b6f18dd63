"""Vehicle speeds from users' files: one speed per scan, time-speed rows, KITTI oxts; the importers carry them."""

import numpy as np
import pytest
from nuscenes_fixture import write_nuscenes_tables

from fact.cli import app
from fact.cliutil import run_app
from fact.errors import FactError
from fact.geometry import from_xyz_rpy
from fact.io.folder import import_folder
from fact.io.kitti import import_kitti, write_kitti_sequence
from fact.io.kitti_poses import write_kitti_poses
from fact.io.nuscenes import import_nuscenes
from fact.io.pointcloud import write_points
from fact.io.scene import Scan, Scene, load_scene, odometry_edges, save_scene
from fact.io.speeds import read_speeds
from fact.io.tum import write_tum
from fact.sensors import HDL64E

# (vf, vl) of each oxts file and the speed over ground hypot(vf, vl)
VF_VL = [(3.0, 4.0), (6.0, -8.0), (0.0, 0.0), (1.5, 2.0)]
SPEEDS = [5.0, 10.0, 0.0, 2.5]


def write_oxts(folder, vf_vl=VF_VL):
    """A KITTI raw oxts folder: data/NNNNNNNNNN.txt rows of 30 numbers, with vn, ve, vu unlike vf, vl."""
    (folder / "data").mkdir(parents=True)
    (folder / "timestamps.txt").write_text("2011-09-26 13:02:25.964389445\n")
    (folder / "dataformat.txt").write_text("lat: latitude of the oxts-unit (deg)\n")
    for k, (vf, vl) in enumerate(vf_vl):
        row = (
            [49.0, 8.4, 112.0, 0.01, -0.02, 1.5, 7.0, -9.0, vf, vl, 100.0] + [0.1] * 12 + [0.5, 0.05] + [4, 9, 5, 5, 6]
        )
        (folder / "data" / f"{k:010d}.txt").write_text(" ".join(repr(v) for v in row) + "\n")
    return folder


def test_one_column(tmp_path):
    f = tmp_path / "speeds.txt"
    f.write_text("# speed m/s\n1.5\n2.0  # braking\n\n0\n3.25,\n")
    assert np.array_equal(read_speeds(f, 4), [1.5, 2.0, 0.0, 3.25])
    # with a selection the file may cover all scans or just the kept ones
    assert np.array_equal(read_speeds(f, 4, sel=[1, 3]), [2.0, 3.25])
    assert np.array_equal(read_speeds(f, 7, sel=[0, 2, 4, 6]), [1.5, 2.0, 0.0, 3.25])


def test_two_columns_interpolated(tmp_path):
    f = tmp_path / "speeds.csv"
    f.write_text("# time, speed\n2.0, 3.0\n0.0, 2.0\n1.0 4.0\n")  # not sorted, commas or spaces
    at = np.array([0.25, 1.5, 2.4, -0.3, 1.0])  # the last-but-one two within the 0.5 s margin take the end values
    np.testing.assert_allclose(read_speeds(f, 5, at), [2.5, 3.5, 3.0, 2.0, 4.0], rtol=0, atol=1e-12)


def test_oxts_folder(tmp_path):
    oxts = write_oxts(tmp_path / "oxts")
    assert np.array_equal(read_speeds(oxts, 4), SPEEDS)
    assert np.array_equal(read_speeds(oxts / "data", 4), SPEEDS)
    assert np.array_equal(read_speeds(oxts, 4, sel=[0, 3]), [5.0, 2.5])


def _fails(match, path, *args, line=None, **kw):
    with pytest.raises(FactError, match=match) as err:
        read_speeds(path, *args, **kw)
    assert str(path) + (f":{line}:" if line else ":") in str(err.value)


def test_errors(tmp_path):
    f = tmp_path / "s.txt"
    _fails("speeds file not found", tmp_path / "nope.txt", 3)
    f.write_text("1.0\n2.0\n3.0\n")
    _fails("3 speeds for 4 scans", f, 4)
    _fails(r"3 speeds for 8 scans \(2 selected\)", f, 8, sel=[0, 4])
    f.write_text("1.0\nfast\n")
    _fails("expected numbers", f, 2, line=2)
    f.write_text("1.0\n-0.2\n")
    _fails("negative", f, 2, line=2)
    f.write_text("1.0\nnan\n")
    _fails("finite", f, 2, line=2)
    f.write_text("0 1.0\n1 2.0 3.0\n")
    _fails("found 3", f, 2, [0.0, 1.0], line=2)
    f.write_text("0 1.0\n2.0\n")
    _fails("expected 2 values like the rows above", f, 2, [0.0, 1.0], line=2)
    f.write_text("# nothing\n")
    _fails("no speeds", f, 2)
    f.write_text("0 1.0\n1 2.0\n")
    _fails("need scan timestamps", f, 2)
    _fails(r"2 of 4 scans lie outside .* 0\.000\.\.1\.000 s \(first: scan 2 at 1\.600 s\)", f, 4, [0, 1.4, 1.6, -0.7])
    # oxts folders
    oxts = write_oxts(tmp_path / "oxts")
    _fails("4 oxts files for 5 scans", oxts / "data", 5)
    bad = oxts / "data" / "0000000002.txt"
    bad.write_text("1 2 3\n")
    with pytest.raises(FactError, match="one row of 30 values, found 3 values") as err:
        read_speeds(oxts, 4)
    assert str(bad) in str(err.value)
    bad.write_text(bad.read_text() * 2)
    with pytest.raises(FactError, match="found 2 rows"):
        read_speeds(oxts, 4)
    (tmp_path / "empty").mkdir()
    _fails("no oxts files", tmp_path / "empty", 4)


@pytest.fixture
def folder(tmp_path):
    rng = np.random.default_rng(0)
    (tmp_path / "scans").mkdir()
    for k in range(4):
        write_points(tmp_path / "scans" / f"scan{k}.ply", rng.uniform(-20, 20, (50, 3)).astype(np.float32))
    poses = np.stack([from_xyz_rpy(i, 0, 0, 0, 0, 0.1 * i) for i in range(4)])
    return tmp_path, poses


def test_folder_import_carries_speeds(folder):
    root, poses = folder
    write_kitti_poses(root / "poses.txt", poses)
    oxts = write_oxts(root / "oxts")
    scene = import_folder(root / "scans", root / "poses.txt", speeds_path=oxts)
    assert np.array_equal(scene.speeds, SPEEDS) and scene.meta["speeds"] == str(oxts)
    assert np.array_equal(load_scene(save_scene(scene, root / "scene")).speeds, SPEEDS)
    assert import_folder(root / "scans", root / "poses.txt").speeds is None
    # time-speed rows need timestamps: TUM poses have them
    (root / "v.txt").write_text("10.0 1.0\n10.4 3.0\n")
    with pytest.raises(FactError, match="need scan timestamps"):
        import_folder(root / "scans", root / "poses.txt", speeds_path=root / "v.txt")
    write_tum(root / "poses.tum", np.array([10.0, 10.1, 10.2, 10.3]), poses)
    scene = import_folder(root / "scans", root / "poses.tum", "tum", speeds_path=root / "v.txt")
    np.testing.assert_allclose(scene.speeds, [1.0, 1.5, 2.0, 2.5], rtol=0, atol=1e-9)


def test_folder_command_option(folder):
    root, poses = folder
    write_kitti_poses(root / "poses.txt", poses)
    (root / "v.txt").write_text("1\n2\n3\n4\n")
    args = ["import", "folder", str(root / "scans"), "--poses", str(root / "poses.txt"), "--out", str(root / "sc")]
    assert run_app(app, "fact", [*args, "--speeds", str(root / "v.txt")]) == 0
    assert np.array_equal(load_scene(root / "sc").speeds, [1, 2, 3, 4])
    (root / "v.txt").write_text("1\n2\n")
    assert run_app(app, "fact", [*args, "--speeds", str(root / "v.txt")]) == 2


def test_kitti_import_carries_speeds(tmp_path):
    rng = np.random.default_rng(1)
    scans = [
        Scan(rng.uniform(-30, 30, (60, 3)).astype(np.float32), rng.random(60).astype(np.float32)) for _ in range(4)
    ]
    gt = np.stack([from_xyz_rpy(2.0 * i, 0, 0, 0, 0, 0.05 * i) for i in range(4)])
    write_kitti_sequence(
        Scene(scans, gt, odometry_edges(gt), HDL64E, gt, "s", np.arange(4) * 0.1), tmp_path, 0, np.eye(4)
    )
    oxts = write_oxts(tmp_path / "oxts")
    est = tmp_path / "poses" / "00.txt"
    scene = import_kitti(tmp_path, "00", est, first=1, step=2, speeds_path=oxts)
    assert np.array_equal(scene.speeds, [10.0, 2.5]) and scene.meta["speeds"] == str(oxts)
    assert np.array_equal(load_scene(save_scene(scene, tmp_path / "scene")).speeds, [10.0, 2.5])
    # time-speed rows on the clock of times.txt, covering just the selected scans (0.1 s and 0.3 s)
    (tmp_path / "v.txt").write_text("0.1 4.0\n0.3 6.0\n")
    scene = import_kitti(tmp_path, "00", est, first=1, step=2, speeds_path=tmp_path / "v.txt")
    np.testing.assert_allclose(scene.speeds, [4.0, 6.0], rtol=0, atol=1e-12)
    with pytest.raises(FactError, match="3 oxts files for 4 scans"):
        import_kitti(tmp_path, "00", est, speeds_path=write_oxts(tmp_path / "short", VF_VL[:3]))


def test_nuscenes_can_bus_speeds(tmp_path):
    exp = write_nuscenes_tables(tmp_path, can_bus=True)
    scene = import_nuscenes(tmp_path, exp["scene"], use_gt_as_estimate=True)
    np.testing.assert_allclose(scene.speeds, [e["speed"] for e in exp["lidar"]], rtol=0, atol=1e-9)
    assert scene.meta["speeds"] == "can_bus pose"
    np.testing.assert_allclose(load_scene(save_scene(scene, tmp_path / "scene")).speeds, scene.speeds, rtol=0, atol=0)
    keys = import_nuscenes(tmp_path, exp["scene"], use_gt_as_estimate=True, sweeps=False)
    np.testing.assert_allclose(keys.speeds, [e["speed"] for e in exp["lidar"] if e["key"]], rtol=0, atol=1e-9)
    can = tmp_path / "can_bus" / "scene-0001_pose.json"
    can.write_text('[{"utime": 1532402927600000, "accel": [0, 0, 0]}]')
    with pytest.raises(FactError, match="need utime .* and vel") as err:
        import_nuscenes(tmp_path, exp["scene"], use_gt_as_estimate=True)
    assert str(can) in str(err.value)
    can.write_text('[{"utime": 1532402927600000, "vel": [1, 0, 0]}]')  # one message, scans up to 0.55 s later
    with pytest.raises(FactError, match="1 of 3 scans lie outside"):
        import_nuscenes(tmp_path, exp["scene"], use_gt_as_estimate=True)
    can.unlink()  # no CAN bus expansion: no speeds, no error
    scene = import_nuscenes(tmp_path, exp["scene"], use_gt_as_estimate=True)
    assert scene.speeds is None and "speeds" not in scene.meta
