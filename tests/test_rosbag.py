"""The ROS bag importer on real bags written with rosbags' writers (ROS 1, ROS 2 sqlite3 and mcap)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from rosbag_fixture import (
    LAYOUT,
    T0_NS,
    TWIST,
    body_pose,
    cloud_msg,
    drive_messages,
    make_drive,
    seconds,
    speed_at,
    twist_msg,
    velocity,
    write_bag,
)

from fact.errors import FactError
from fact.geometry import from_xyz_rpy
from fact.io.kitti_poses import write_kitti_poses
from fact.io.rosbag import decode_cloud, import_rosbag, interpolate_poses, read_scene
from fact.io.tum import write_tum

DRIVE = make_drive()
STAMPS = np.array([seconds(ns) for ns in DRIVE.stamps_ns])


@pytest.fixture(scope="module")
def bags(tmp_path_factory) -> dict[str, Path]:
    """The drive as a ROS 1 bag, ROS 2 sqlite3 and mcap bags, plus a TUM trajectory of the body."""
    root = tmp_path_factory.mktemp("bags")
    out = {kind: write_bag(root / name, kind, lambda s: drive_messages(s, DRIVE))
           for kind, name in (("ros1", "drive.bag"), ("sqlite3", "drive2"), ("mcap", "drive_mcap"))}  # fmt: skip
    out["tum"] = root / "body.tum"
    write_tum(out["tum"], STAMPS, DRIVE.body)
    return out


def assert_drive(scene, idx=range(len(DRIVE.points)), body=DRIVE.body):
    """The scene holds the drive's clouds idx (points, intensity, stamps) at the given body poses."""
    assert len(scene) == len(idx)
    for scan, k in zip(scene.scans, idx, strict=True):
        assert scan.points.dtype == np.float32 and np.array_equal(scan.points, DRIVE.points[k])
        assert np.array_equal(scan.intensity, DRIVE.intensity[k])
    np.testing.assert_allclose(scene.timestamps, STAMPS[list(idx)], rtol=0, atol=1e-9)
    np.testing.assert_allclose(scene.poses, body[list(idx)], atol=1e-9)
    assert [(e.target, e.source) for e in scene.edges] == [(i, i + 1) for i in range(len(idx) - 1)]
    assert scene.gt_poses is None


def test_ros1_bag_with_tum_poses_decodes_padded_reordered_clouds(bags):
    scene = import_rosbag(bags["ros1"], poses=bags["tum"])
    assert LAYOUT.names[:2] == ("intensity", "z") and LAYOUT.itemsize == 36  # reordered, padded
    assert sum(r.size for r in DRIVE.raw) - sum(len(p) for p in DRIVE.points) == 6 * len(DRIVE.raw)  # 6 dropped each
    assert_drive(scene)
    assert scene.name == "drive"
    assert scene.meta["source"] == "rosbag" and scene.meta["topic"] == "/points"
    assert scene.meta["bag"] == str(bags["ros1"]) and scene.meta["poses"] == str(bags["tum"])


@pytest.mark.parametrize("kind", ["sqlite3", "mcap"])
def test_ros2_bag_gives_the_scene_of_the_ros1_bag(bags, kind):
    one, two = import_rosbag(bags["ros1"], poses=bags["tum"]), import_rosbag(bags[kind], poses=bags["tum"])
    assert_drive(two)
    for a, b in zip(one.scans, two.scans, strict=True):
        assert np.array_equal(a.points, b.points) and np.array_equal(a.intensity, b.intensity)
    assert np.array_equal(one.poses, two.poses) and np.array_equal(one.timestamps, two.timestamps)


def test_ros2_storage_file_reads_its_folder_or_itself(bags, tmp_path):
    for kind, suffix in (("sqlite3", ".db3"), ("mcap", ".mcap")):
        (file,) = bags[kind].glob(f"*{suffix}")
        scene = import_rosbag(file, odom_topic="/odom")
        assert scene.meta["bag"] == str(bags[kind])
        assert_drive(scene)
    (tmp_path / "alone.mcap").write_bytes(next(bags["mcap"].glob("*.mcap")).read_bytes())  # no metadata.yaml
    scene = import_rosbag(tmp_path / "alone.mcap", odom_topic="/odom")
    assert_drive(scene)
    assert scene.name == "alone"


def test_poses_interpolated_midway_between_trajectory_poses(bags, tmp_path):
    times = np.concatenate([STAMPS - 0.05, [STAMPS[-1] + 0.05]])  # every cloud stamp half-way between two poses
    write_tum(tmp_path / "mid.tum", times, np.stack([body_pose(t) for t in times]))
    assert_drive(import_rosbag(bags["ros1"], poses=tmp_path / "mid.tum"))


def test_interpolation_against_hand_computed_values():
    # Identity at t=10, (2, 0, 0) turned 90 deg about z at t=11: at t=10.5 half of both, at t=10.25 a quarter.
    poses = np.stack([np.eye(4), from_xyz_rpy(2, 0, 0, 0, 0, np.pi / 2)])
    got = interpolate_poses(np.array([10.0, 11.0]), poses, np.array([10.5, 10.25, 11.0005]), "traj")
    c, s = np.cos(np.pi / 4), np.sin(np.pi / 4)
    np.testing.assert_allclose(got[0], [[c, -s, 0, 1], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], atol=1e-12)
    c, s = np.cos(np.pi / 8), np.sin(np.pi / 8)
    np.testing.assert_allclose(got[1], [[c, -s, 0, 0.5], [s, c, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]], atol=1e-12)
    np.testing.assert_allclose(got[2], poses[1], atol=1e-12)  # within the 1 ms tolerance: the end pose
    with pytest.raises(FactError, match=r"traj: scan 1 \(stamp 11\.002000 s\) is 0\.002 s after the end"):
        interpolate_poses(np.array([10.0, 11.0]), poses, np.array([10.5, 11.002]), "traj")


def test_odometry_topic_poses(bags):
    scene = import_rosbag(bags["sqlite3"], odom_topic="/odom")
    assert_drive(scene)
    assert scene.meta["poses"] == "topic /odom"


def test_extrinsic_applied_to_body_poses(bags, tmp_path):
    T_body_lidar = from_xyz_rpy(0.3, -0.1, 1.2, 0.02, -0.01, 1.5)
    np.savetxt(tmp_path / "extrinsic.txt", T_body_lidar[:3])  # 3x4
    scene = import_rosbag(bags["ros1"], poses=bags["tum"], extrinsic=tmp_path / "extrinsic.txt")
    assert_drive(scene, body=DRIVE.body @ T_body_lidar)
    odo = import_rosbag(bags["mcap"], odom_topic="/odom", extrinsic=tmp_path / "extrinsic.txt")
    np.testing.assert_allclose(odo.poses, scene.poses, atol=1e-9)


def test_selection_first_last_step(bags):
    assert_drive(import_rosbag(bags["ros1"], poses=bags["tum"], first=1, last=4, step=2), idx=[1, 3])
    assert_drive(import_rosbag(bags["mcap"], odom_topic="/odom", first=2), idx=range(2, 6))
    with pytest.raises(FactError, match="keeps 1 of 6 scans"):
        import_rosbag(bags["ros1"], poses=bags["tum"], first=5)
    with pytest.raises(FactError, match="bad frame selection"):
        import_rosbag(bags["ros1"], poses=bags["tum"], step=0)


def test_kitti_poses_one_per_kept_scan(bags, tmp_path):
    write_kitti_poses(tmp_path / "kept.txt", DRIVE.body[[0, 2, 4]])
    assert_drive(import_rosbag(bags["ros1"], poses=tmp_path / "kept.txt", pose_format="kitti", step=2), [0, 2, 4])
    write_kitti_poses(tmp_path / "all.txt", DRIVE.body)  # one per cloud of the topic: the kept ones are used
    assert_drive(import_rosbag(bags["ros1"], poses=tmp_path / "all.txt", pose_format="kitti", step=2), [0, 2, 4])
    write_kitti_poses(tmp_path / "short.txt", DRIVE.body[:4])
    with pytest.raises(FactError, match="short.txt: 4 poses for 6 scans"):
        import_rosbag(bags["ros1"], poses=tmp_path / "short.txt", pose_format="kitti")
    with pytest.raises(FactError, match="unknown pose format 'g2o'"):
        import_rosbag(bags["ros1"], poses=tmp_path / "short.txt", pose_format="g2o")


def test_odometry_runs_only_without_poses(bags, tmp_path):
    calls = []

    def odometry(scans, sensor):
        calls.append((len(scans), sensor.name))
        return np.tile(np.eye(4), (len(scans), 1, 1)), []

    scene = read_scene(bags["ros1"], odometry=odometry, sensor="os128", topic="", first=0, last=None, step=1)
    assert calls == [(6, "os128")] and scene.meta["poses"] == "odometry" and scene.edges == []
    read_scene(bags["ros1"], odometry=odometry, poses=bags["tum"])
    assert len(calls) == 1
    with pytest.raises(FactError, match="no poses: give --poses, --odom-topic or an odometry method"):
        read_scene(bags["ros1"], odometry=None)
    np.savetxt(tmp_path / "ext.txt", np.eye(4))
    with pytest.raises(FactError, match="--extrinsic applies to the body poses"):
        read_scene(bags["ros1"], odometry=odometry, extrinsic=tmp_path / "ext.txt")
    with pytest.raises(FactError, match="give --poses or --odom-topic, not both"):
        read_scene(bags["ros1"], poses=bags["tum"], odom_topic="/odom")


def test_topic_errors(bags):
    with pytest.raises(
        FactError, match=r"no topic '/lidar' in the bag \(sensor_msgs/msg/PointCloud2 topics: /points\)"
    ):
        import_rosbag(bags["ros1"], topic="/lidar", poses=bags["tum"])
    with pytest.raises(FactError, match="topic /odom holds nav_msgs/msg/Odometry, not sensor_msgs/msg/PointCloud2"):
        import_rosbag(bags["sqlite3"], topic="/odom", poses=bags["tum"])
    with pytest.raises(FactError, match="topic /points holds sensor_msgs/msg/PointCloud2, not nav_msgs/msg/Odometry"):
        import_rosbag(bags["mcap"], odom_topic="/points")


def cloud(store_name: str, fields, rec, bigendian=False):
    from rosbags.typesys import Stores, get_typestore

    return cloud_msg(get_typestore(getattr(Stores, store_name)), T0_NS, rec, fields, bigendian)


def test_decode_big_endian_float64_and_integer_intensity():
    dt = np.dtype({"names": ["reflectivity", "x", "y", "z"], "formats": [">u2", ">f8", ">f8", ">f8"],
                   "offsets": [0, 8, 16, 24], "itemsize": 32})  # fmt: skip
    rec = np.zeros((1, 4), dt)
    rec["x"], rec["y"], rec["z"], rec["reflectivity"] = [1, 0, np.nan, -4.5], [2, 0, 1, 5], [3, 0, 1, 6], [7, 8, 9, 300]
    msg = cloud("ROS2_HUMBLE", [("reflectivity", 0, 4), ("x", 8, 8), ("y", 16, 8), ("z", 24, 8)], rec, True)
    scan = decode_cloud(msg, "/os")
    assert np.array_equal(scan.points, np.array([[1, 2, 3], [-4.5, 5, 6]], np.float32))
    assert scan.intensity.dtype == np.float32 and np.array_equal(scan.intensity, [7, 300])


def test_decode_without_intensity_and_without_xyz():
    rec = np.zeros((3, 1), np.dtype([("x", "<f4"), ("y", "<f4"), ("z", "<f4")]))
    rec["x"] = [[1], [2], [3]]
    scan = decode_cloud(cloud("ROS1_NOETIC", [("x", 0, 7), ("y", 4, 7), ("z", 8, 7)], rec), "/p")
    assert scan.intensity is None and np.array_equal(scan.points[:, 0], [1, 2, 3])
    with pytest.raises(FactError, match="PointCloud2 on /p has no x, y, z fields"):
        decode_cloud(cloud("ROS1_NOETIC", [("x", 0, 7), ("y", 4, 7), ("range", 8, 7)], rec), "/p")
    with pytest.raises(FactError, match="unknown datatype 9"):
        decode_cloud(cloud("ROS1_NOETIC", [("x", 0, 7), ("y", 4, 7), ("z", 8, 9)], rec), "/p")
    with pytest.raises(FactError, match="field 'z' \\(offset 8\\) runs past point_step 12"):
        decode_cloud(cloud("ROS1_NOETIC", [("x", 0, 7), ("y", 4, 7), ("z", 8, 8)], rec), "/p")


def test_damaged_bags_are_unreadable(bags, tmp_path):
    (tmp_path / "cut.bag").write_bytes(bags["ros1"].read_bytes()[:20000])
    with pytest.raises(FactError, match=r"cut.bag: unreadable bag: "):
        import_rosbag(tmp_path / "cut.bag", odom_topic="/odom")
    (tmp_path / "cut").mkdir()
    for f in bags["mcap"].iterdir():
        data = bytearray(f.read_bytes())
        if f.suffix == ".mcap":
            data[len(data) // 3 : len(data) // 3 + 4000] = bytes(4000)
        (tmp_path / "cut" / f.name).write_bytes(bytes(data))
    with pytest.raises(FactError, match=r"cut: unreadable bag: "):
        import_rosbag(tmp_path / "cut", odom_topic="/odom")


def test_cloud_without_valid_points(tmp_path):
    drive = make_drive(n=3)
    drive.raw[1]["x"] = np.nan
    bag = write_bag(tmp_path / "nan.bag", "ros1", lambda s: drive_messages(s, drive))
    with pytest.raises(FactError, match="nan.bag: cloud 1 on /points holds no valid points"):
        import_rosbag(bag, odom_topic="/odom")


def test_source_errors(tmp_path):
    with pytest.raises(FactError, match="bag not found"):
        import_rosbag(tmp_path / "none.bag")
    with pytest.raises(FactError, match="not a ROS 2 bag folder"):
        import_rosbag(tmp_path)
    (tmp_path / "junk.bag").write_text("not a bag\n")
    with pytest.raises(FactError, match="junk.bag: unreadable bag: "):
        import_rosbag(tmp_path / "junk.bag")


# Speeds over ground: a file or a topic beside the lidar.

SPEEDS = np.array([speed_at(t) for t in STAMPS])  # 5 * (1 + t - t0): 5.0, 5.5, ... 7.5 m/s


def _speed_messages(store):
    return drive_messages(store, DRIVE, twist_topic="/twist", wheel_topic="/wheel")


@pytest.fixture(scope="module")
def speed_bags(tmp_path_factory) -> dict[str, Path]:
    """The drive plus a TwistStamped /twist and an Odometry /wheel speed topic, and an empty TwistStamped /dead."""
    root = tmp_path_factory.mktemp("speed_bags")
    return {kind: write_bag(root / name, kind, _speed_messages, empty=[("/dead", TWIST)])
            for kind, name in (("ros1", "speeds.bag"), ("mcap", "speeds_mcap"))}  # fmt: skip


@pytest.mark.parametrize("kind", ["ros1", "mcap"])
@pytest.mark.parametrize("speed_topic", ["/twist", "/wheel"])
def test_speed_topic_interpolated_at_the_cloud_stamps(speed_bags, kind, speed_topic):
    scene = import_rosbag(speed_bags[kind], odom_topic="/odom", speed_topic=speed_topic)
    assert_drive(scene)  # the speed topics change nothing else
    np.testing.assert_allclose(scene.speeds, SPEEDS, rtol=0, atol=1e-9)  # hypot(x, y), not z; header stamps
    assert scene.meta["speeds"] == f"topic {speed_topic}"
    kept = import_rosbag(speed_bags[kind], odom_topic="/odom", speed_topic=speed_topic, first=1, step=2)
    np.testing.assert_allclose(kept.speeds, SPEEDS[[1, 3, 5]], rtol=0, atol=1e-9)


def test_no_speeds_without_an_option(speed_bags):
    scene = import_rosbag(speed_bags["ros1"], odom_topic="/odom")
    assert scene.speeds is None and "speeds" not in scene.meta


def test_speeds_file_on_the_cloud_stamps(bags, tmp_path):
    (tmp_path / "v.txt").write_text("".join(f"{t:.6f} {2 * (t - STAMPS[0]):.6f}\n" for t in (STAMPS[0], STAMPS[-1])))
    scene = import_rosbag(bags["ros1"], poses=bags["tum"], speeds=tmp_path / "v.txt")
    np.testing.assert_allclose(scene.speeds, [0.0, 0.2, 0.4, 0.6, 0.8, 1.0], rtol=0, atol=1e-6)
    assert scene.meta["speeds"] == str(tmp_path / "v.txt")
    (tmp_path / "per_scan.txt").write_text("1\n2\n3\n4\n5\n6\n")  # one per cloud of the topic: the kept ones used
    scene = import_rosbag(bags["mcap"], odom_topic="/odom", speeds=tmp_path / "per_scan.txt", step=2)
    assert np.array_equal(scene.speeds, [1, 3, 5])
    (tmp_path / "late.txt").write_text(f"{STAMPS[0] + 60} 1.0\n{STAMPS[0] + 61} 1.0\n")
    with pytest.raises(FactError, match="late.txt: 6 of 6 scans lie outside the speeds' time range"):
        import_rosbag(bags["ros1"], poses=bags["tum"], speeds=tmp_path / "late.txt")


def test_speed_topic_errors(speed_bags, tmp_path):
    bag = speed_bags["ros1"]
    with pytest.raises(FactError, match=r"no speed topic '/can' in the bag \(topics: /dead \(geometry_msgs/msg/Twist"):
        import_rosbag(bag, odom_topic="/odom", speed_topic="/can")
    with pytest.raises(
        FactError,
        match="speed topic /points holds sensor_msgs/msg/PointCloud2, not nav_msgs/msg/Odometry or "
        "geometry_msgs/msg/TwistStamped",
    ):
        import_rosbag(bag, odom_topic="/odom", speed_topic="/points")
    with pytest.raises(FactError, match="speeds.bag: speed topic /dead holds no messages"):
        import_rosbag(bag, odom_topic="/odom", speed_topic="/dead")
    with pytest.raises(FactError, match="--speed-topic /odom is also --odom-topic: speeds must come from a source "
                       "independent of the poses"):  # fmt: skip
        import_rosbag(bag, odom_topic="/odom", speed_topic="/odom")
    (tmp_path / "v.txt").write_text("1\n" * 6)
    with pytest.raises(FactError, match="give --speeds or --speed-topic, not both"):
        import_rosbag(bag, odom_topic="/odom", speeds=tmp_path / "v.txt", speed_topic="/twist")


def test_speed_topic_outside_the_clouds_time(tmp_path):
    def early(store):  # a twist from 1.05 s to 0.25 s before the first cloud
        ends = range(T0_NS - 1_050_000_000, T0_NS - 250_000_000 + 1, 100_000_000)
        twist = [("/twist", TWIST, ns, twist_msg(store, ns, velocity(seconds(ns)))) for ns in ends]
        return drive_messages(store, DRIVE) + twist

    bag = write_bag(tmp_path / "early.bag", "ros1", early)
    with pytest.raises(FactError, match=r"early.bag: topic /twist: 3 of 6 scans lie outside .* \(first: scan 3 "):
        import_rosbag(bag, odom_topic="/odom", speed_topic="/twist")
    # within 0.5 s of the series' end: the end value
    scene = import_rosbag(bag, odom_topic="/odom", speed_topic="/twist", last=2)
    np.testing.assert_allclose(scene.speeds, [3.75] * 3, rtol=0, atol=1e-9)


# The command line, end to end.


def run(argv: list[str]) -> int:
    from fact.cli import app
    from fact.cliutil import run_app

    return run_app(app, "fact", ["import", "rosbag", *argv])


def test_cli_round_trip(bags, tmp_path):
    from fact.io.scene import load_scene

    out = tmp_path / "scene"
    assert run([str(bags["mcap"]), "--out", str(out), "--poses", str(bags["tum"]), "--step", "2"]) == 0
    scene = load_scene(out)
    assert_drive(scene, idx=[0, 2, 4])
    assert scene.meta["source"] == "rosbag" and scene.name == "drive_mcap"


def test_cli_odom_topic(bags, tmp_path):
    from fact.io.scene import load_scene

    assert run([str(bags["ros1"]), "--out", str(tmp_path / "s"), "--odom-topic", "/odom", "--last", "2"]) == 0
    assert_drive(load_scene(tmp_path / "s"), idx=range(3))


def test_cli_speed_topic(speed_bags, tmp_path, capsys):
    from fact.io.scene import load_scene

    args = [str(speed_bags["mcap"]), "--out", str(tmp_path / "s"), "--odom-topic", "/odom"]
    assert run([*args, "--speed-topic", "/wheel"]) == 0
    np.testing.assert_allclose(load_scene(tmp_path / "s").speeds, SPEEDS, rtol=0, atol=1e-9)
    capsys.readouterr()
    assert run([*args[:2], str(tmp_path / "t"), "--odom-topic", "/odom", "--speed-topic", "/odom"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "independent of the poses (e.g. wheel odometry or the CAN bus" in err, err
    assert not (tmp_path / "t").exists()


def _odom_only(store):
    return drive_messages(store, DRIVE, cloud_topics=())


def _two_cloud_topics(store):
    return drive_messages(store, DRIVE, cloud_topics=("/front", "/rear"), odom_topic=None)


@pytest.mark.parametrize(
    "case, message",
    [
        ("no_cloud", "no sensor_msgs/msg/PointCloud2 topic in the bag (topics: /odom (nav_msgs/msg/Odometry))"),
        ("two_topics", "2 sensor_msgs/msg/PointCloud2 topics: /front, /rear: choose one with --topic"),
        ("outside", "scan 5 (stamp 1700000000.512300 s) is 0.100 s after the end of the trajectory"),
        ("not_a_bag", "not a ROS bag: expected a ROS 1 .bag file or a ROS 2 bag folder"),
    ],
)
def test_cli_errors_are_one_line(bags, tmp_path, capsys, case, message):
    source, extra = bags["ros1"], ["--poses", str(bags["tum"])]
    if case == "no_cloud":
        source = write_bag(tmp_path / "odom.bag", "ros1", _odom_only)
    elif case == "two_topics":
        source = write_bag(tmp_path / "two", "sqlite3", _two_cloud_topics)
    elif case == "outside":
        write_tum(tmp_path / "short.tum", STAMPS[:5], DRIVE.body[:5])
        extra = ["--poses", str(tmp_path / "short.tum")]
    else:
        source = tmp_path / "scan.pcd"
        source.write_text("# .PCD v0.7\n")
    capsys.readouterr()
    assert run([str(source), "--out", str(tmp_path / "out"), *extra]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("fact: error: ") and message in err, err
    assert not (tmp_path / "out").exists()
