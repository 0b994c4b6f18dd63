"""ROS 1 .bag files and ROS 2 bags (sqlite3, mcap): sensor_msgs/PointCloud2 scans, read with ``rosbags``.

The scan poses are T_world_body @ T_body_lidar, the body poses from a trajectory file (TUM: interpolated at the
clouds' header stamps; KITTI: one per kept scan), from a nav_msgs/Odometry topic (interpolated likewise) or, with
neither, from odometry over the scans. Speeds over ground (Scene.speeds) may come from a speeds file or from an
Odometry/TwistStamped topic of a source independent of the poses (wheel odometry, CAN bus). A cloud's time field
(fact.io.point_times.TIME_FIELDS) gives its points' times, relative to the header stamp; ``deskew`` deskews them
(fact.io.deskewing). The decoded clouds are held in memory: --first/--last/--step bound it.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from fact.errors import FactError, first_line
from fact.io.assemble import check_count, frame_indices, scene_from_scans
from fact.io.deskewing import Deskew, as_deskew
from fact.io.importers import Option, require
from fact.io.kitti_poses import read_kitti_poses
from fact.io.point_times import point_times, time_field
from fact.io.scene import Odometry, Scan, Scene
from fact.io.speeds import interpolate_speeds, read_speeds
from fact.io.transform import read_transform
from fact.io.tum import read_tum
from fact.sensors import get_sensor

POINTCLOUD2 = "sensor_msgs/msg/PointCloud2"
ODOMETRY = "nav_msgs/msg/Odometry"
TWIST = "geometry_msgs/msg/TwistStamped"
SPEED_TYPES = (ODOMETRY, TWIST)  # the message types of --speed-topic
# sensor_msgs/PointField datatypes INT8 .. FLOAT64.
FIELD_TYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}
INTENSITY_FIELDS = ("intensity", "reflectivity", "i")
# A cloud stamp may lie this far outside the trajectory's time span (the end pose is used): clock rounding,
# a trajectory written at the first/last scan's stamp with printed decimals. Beyond it: FactError.
STAMP_TOLERANCE_S = 1e-3


def bag_path(source: str | Path) -> Path:
    """The path to open: a .bag file, a ROS 2 bag folder, or the folder of a .mcap/.db3 file (the file alone
    when its folder has no metadata.yaml)."""
    path = Path(source)
    if not path.exists():
        raise FactError("bag not found", path)
    if path.is_dir() and not (path / "metadata.yaml").is_file():
        raise FactError("not a ROS 2 bag folder (no metadata.yaml)", path)
    if path.is_file() and path.suffix in (".mcap", ".db3"):
        return path.parent if (path.parent / "metadata.yaml").is_file() else path
    if path.is_file() and path.suffix != ".bag":
        raise FactError("not a ROS bag: expected a ROS 1 .bag file or a ROS 2 bag folder", path)
    return path


def cloud_dtype(fields: list[Any], point_step: int, bigendian: bool) -> np.dtype:
    """Structured dtype of one PointCloud2 point from its fields (name, offset, datatype, count)."""
    order, names, formats, offsets = ">" if bigendian else "<", [], [], []
    for f in fields:
        if f.datatype not in FIELD_TYPES:
            raise ValueError(f"field {f.name!r} has unknown datatype {f.datatype}")
        if f.name in names:
            continue
        fmt, count = order + FIELD_TYPES[f.datatype], max(f.count, 1)
        if f.offset + np.dtype(fmt).itemsize * count > point_step:
            raise ValueError(f"field {f.name!r} (offset {f.offset}) runs past point_step {point_step}")
        names.append(f.name)
        formats.append(fmt if count == 1 else (fmt, (count,)))
        offsets.append(f.offset)
    return np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": point_step})


def _column(points: np.ndarray, name: str) -> np.ndarray:
    col = points[name]
    return (col if col.ndim == 1 else col[:, 0]).astype(np.float32)


def decode_cloud(msg: Any, topic: str, path: Path | None = None) -> Scan:
    """A Scan (float32 x, y, z, intensity and per-point times, relative to the header stamp, when fields have
    them) of a PointCloud2 message; NaN/inf and (0,0,0) points dropped. ``path`` names the bag in an error."""
    names = {f.name for f in msg.fields}
    if not {"x", "y", "z"} <= names:
        raise FactError(f"PointCloud2 on {topic} has no x, y, z fields (fields: {', '.join(sorted(names))})")
    data, h, w, step, row = np.asarray(msg.data, np.uint8), msg.height, msg.width, msg.point_step, msg.row_step
    if h and w and (step < 1 or row < w * step or data.size < (h - 1) * row + w * step):
        raise FactError(f"PointCloud2 on {topic}: {data.size} bytes for {h}x{w} points (point_step {step}, "
                        f"row_step {row})")  # fmt: skip
    try:
        dtype = cloud_dtype(msg.fields, step, bool(msg.is_bigendian))
    except ValueError as e:
        raise FactError(f"PointCloud2 on {topic}: bad fields: {e}") from None
    grid = np.ndarray((h, w), dtype, buffer=data, strides=(row, step)) if h and w else np.zeros(0, dtype)
    pts = grid.reshape(-1)
    xyz = np.stack([_column(pts, c) for c in "xyz"], axis=1)
    keep = np.isfinite(xyz).all(axis=1) & (xyz != 0).any(axis=1)
    name = next((n for n in INTENSITY_FIELDS if n in names), None)
    inten = None if name is None else np.nan_to_num(_column(pts, name)[keep], nan=0.0, posinf=0.0, neginf=0.0)
    times = None
    if (tname := time_field(names)) is not None:
        col, stamp = pts[tname], stamp_s(msg)
        raw = (col if col.ndim == 1 else col[:, 0])[keep]
        times = point_times(raw, stamp, path, tname, f"PointCloud2 on {topic} (stamp {stamp:.6f} s): ")
    return Scan(np.ascontiguousarray(xyz[keep]), inten, times)


def stamp_s(msg: Any) -> float:
    """The header stamp of a message in seconds."""
    return msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9


def interpolate_poses(times: np.ndarray, poses: np.ndarray, stamps: np.ndarray, source: str) -> np.ndarray:
    """Poses at ``stamps``: linear in translation, slerp in rotation between the bracketing ``(times, poses)``.

    A stamp more than STAMP_TOLERANCE_S outside the trajectory's span is refused, naming the scan and ``source``."""
    from scipy.spatial.transform import Rotation, Slerp

    times, first = np.unique(times, return_index=True)  # sorted, duplicates dropped
    poses = poses[first]
    off = np.maximum(times[0] - stamps, stamps - times[-1])
    if (bad := np.flatnonzero(off > STAMP_TOLERANCE_S)).size:
        k, t = int(bad[0]), float(stamps[bad[0]])
        side = "before the start" if t < times[0] else "after the end"
        raise FactError(f"{source}: scan {k} (stamp {t:.6f} s) is {off[k]:.3f} s {side} of the trajectory "
                        f"({times[0]:.6f} .. {times[-1]:.6f} s)")  # fmt: skip
    t = np.clip(stamps, times[0], times[-1])
    out = np.tile(np.eye(4), (len(t), 1, 1))
    if len(times) == 1:
        out[:] = poses[0]
        return out
    out[:, :3, :3] = Slerp(times, Rotation.from_matrix(poses[:, :3, :3]))(t).as_matrix()
    out[:, :3, 3] = np.stack([np.interp(t, times, poses[:, d, 3]) for d in range(3)], axis=1)
    return out


def odometry_pose(msg: Any, where: str) -> np.ndarray:
    """T_world_body of a nav_msgs/Odometry message (pose.pose); ``where`` names it in an error."""
    from scipy.spatial.transform import Rotation

    p, q = msg.pose.pose.position, msg.pose.pose.orientation
    quat = np.array([q.x, q.y, q.z, q.w], dtype=np.float64)
    if not np.linalg.norm(quat) > 1e-9:
        raise FactError(f"{where}: an odometry message has a zero quaternion")
    T = np.eye(4)
    T[:3, :3], T[:3, 3] = Rotation.from_quat(quat / np.linalg.norm(quat)).as_matrix(), (p.x, p.y, p.z)
    return T


def message_speed(msg: Any, msgtype: str) -> float:
    """Speed over ground (m/s) of an Odometry message (its twist, in the child/body frame) or a TwistStamped:
    hypot of the linear velocity's x and y."""
    v = msg.twist.twist.linear if msgtype == ODOMETRY else msg.twist.linear
    return float(np.hypot(v.x, v.y))


def _listing(topics: dict[str, Any]) -> str:
    return ", ".join(f"{name} ({info.msgtype})" for name, info in sorted(topics.items())) or "none"


def _speed_topic(topics: dict[str, Any], topic: str, path: Path) -> None:
    """Check that ``topic`` is in the bag and holds one of SPEED_TYPES."""
    if topic not in topics:
        raise FactError(f"no speed topic {topic!r} in the bag (topics: {_listing(topics)})", path)
    if topics[topic].msgtype not in SPEED_TYPES:
        raise FactError(f"speed topic {topic} holds {topics[topic].msgtype}, not {' or '.join(SPEED_TYPES)}", path)


def _topic(topics: dict[str, Any], topic: str, msgtype: str, path: Path) -> str:
    """The topic to read (the only one of ``msgtype`` when ``topic`` is empty), checked for its type."""
    found = sorted(name for name, info in topics.items() if info.msgtype == msgtype)
    listing = f"{msgtype} topics: {', '.join(found) or 'none'}"
    if not topic and not found:
        raise FactError(f"no {msgtype} topic in the bag (topics: {_listing(topics)})", path)
    if not topic and len(found) > 1:
        raise FactError(f"{len(found)} {listing}: choose one with --topic", path)
    topic = topic or found[0]
    if topic not in topics:
        raise FactError(f"no topic {topic!r} in the bag ({listing})", path)
    if topics[topic].msgtype != msgtype:
        raise FactError(f"topic {topic} holds {topics[topic].msgtype}, not {msgtype}", path)
    return topic


@dataclass
class BagClouds:
    """What one pass over a bag found: the kept clouds of a topic and the odometry and speed messages, if asked
    for."""

    path: Path
    topic: str
    n: int  # clouds on the topic
    sel: range  # the indices kept
    scans: list[Scan] = field(default_factory=list)
    stamps: list[float] = field(default_factory=list)  # header stamps of the kept clouds, s
    odom_t: list[float] = field(default_factory=list)
    odom_T: list[np.ndarray] = field(default_factory=list)  # T_world_body
    speed_t: list[float] = field(default_factory=list)
    speed_v: list[float] = field(default_factory=list)  # m/s


@contextmanager
def _unreadable(path: Path) -> Iterator[None]:
    """Any error of rosbags itself (a damaged file raises all sorts) as a one-line FactError naming the bag."""
    try:
        yield
    except FactError:
        raise
    except Exception as e:
        raise FactError(f"unreadable bag: {first_line(e) or type(e).__name__}", path) from None


def _messages(reader: Any, topics: tuple[str, ...], path: Path) -> Iterator[tuple[Any, bytes]]:
    """(connection, raw message) of the topics in bag order; the errors of the caller's loop body pass through."""
    with _unreadable(path):
        for con, _, raw in reader.messages([c for c in reader.connections if c.topic in topics]):
            yield con, raw


def read_bag(
    path: Path, topic: str, odom_topic: str, select: Callable[[int], range], speed_topic: str = ""
) -> BagClouds:
    """One pass over the bag: the clouds ``select(n)`` keeps of the n on ``topic`` and, if named, the
    odometry messages of ``odom_topic`` and the speeds of ``speed_topic``."""
    require("rosbags", "rosbag")
    from rosbags.highlevel import AnyReader
    from rosbags.typesys import Stores, get_typestore

    with _unreadable(path):
        reader = AnyReader([path], default_typestore=get_typestore(Stores.ROS2_HUMBLE))
        reader.open()
    try:
        topic = _topic(reader.topics, topic, POINTCLOUD2, path)
        if odom_topic:
            _topic(reader.topics, odom_topic, ODOMETRY, path)
        if speed_topic:
            _speed_topic(reader.topics, speed_topic, path)
        n = reader.topics[topic].msgcount
        out, k = BagClouds(path, topic, n, select(n)), 0
        for con, raw in _messages(reader, (topic, odom_topic, speed_topic), path):
            if con.topic != topic:
                with _unreadable(path):
                    msg = reader.deserialize(raw, con.msgtype)
                if con.topic == odom_topic:
                    out.odom_t.append(stamp_s(msg))
                    out.odom_T.append(odometry_pose(msg, f"{path}: {odom_topic}"))
                if con.topic == speed_topic:
                    out.speed_t.append(stamp_s(msg))
                    out.speed_v.append(message_speed(msg, con.msgtype))
                continue
            if k in out.sel:
                with _unreadable(path):
                    msg = reader.deserialize(raw, con.msgtype)
                out.scans.append(scan := decode_cloud(msg, topic, path))
                if not len(scan.points):
                    raise FactError(f"cloud {k} on {topic} holds no valid points (skip it with --first/--last)", path)
                out.stamps.append(stamp_s(msg))
            k += 1
    finally:
        with _unreadable(path):
            reader.close()
    if k != n:
        raise FactError(f"the bag's index counts {n} messages on {topic}, but {k} were read", path)
    return out


def body_poses(bag: BagClouds, poses: Path | None, pose_format: str, odom_topic: str) -> tuple[np.ndarray | None, str]:
    """T_world_body of the kept scans and where they came from (None: to be estimated by odometry)."""
    stamps, sel = np.asarray(bag.stamps, dtype=np.float64), bag.sel
    if poses is not None and odom_topic:
        raise FactError("give --poses or --odom-topic, not both")
    if poses is not None:
        if pose_format == "tum":
            return interpolate_poses(*read_tum(poses), stamps, str(poses)), str(poses)
        if pose_format != "kitti":
            raise FactError(f"unknown pose format {pose_format!r} (expected tum or kitti)")
        T = read_kitti_poses(poses)
        if len(T) == bag.n != len(sel):
            return T[list(sel)], str(poses)
        check_count(len(T), len(sel), poses)
        return T, str(poses)
    if odom_topic:
        if not bag.odom_t:
            raise FactError(f"odometry topic {odom_topic} holds no messages", bag.path)
        T = interpolate_poses(np.array(bag.odom_t), np.stack(bag.odom_T), stamps, f"{bag.path}: topic {odom_topic}")
        return T, f"topic {odom_topic}"
    return None, "odometry"


def scan_speeds(bag: BagClouds, speeds: Path | None, speed_topic: str) -> tuple[np.ndarray | None, str | None]:
    """Speeds over ground (m/s) of the kept scans and where they came from (None, None: no speeds)."""
    stamps = np.asarray(bag.stamps, dtype=np.float64)
    if speeds is not None:
        return read_speeds(speeds, bag.n, stamps, bag.sel), str(speeds)
    if not speed_topic:
        return None, None
    if not bag.speed_t:
        raise FactError(f"speed topic {speed_topic} holds no messages", bag.path)
    where = f"{bag.path}: topic {speed_topic}"
    return interpolate_speeds(np.array(bag.speed_t), np.array(bag.speed_v), stamps, where), f"topic {speed_topic}"


def check_speed_source(speeds: Path | None, speed_topic: str, odom_topic: str) -> None:
    """Refuse two speed sources, and speeds taken from the odometry whose poses are being checked."""
    if speeds is not None and speed_topic:
        raise FactError("give --speeds or --speed-topic, not both")
    if speed_topic and speed_topic == odom_topic:
        raise FactError(f"--speed-topic {speed_topic} is also --odom-topic: speeds must come from a source "
                        "independent of the poses (e.g. wheel odometry or the CAN bus, not the odometry being "
                        "checked)")  # fmt: skip


def import_rosbag(
    source: str | Path,
    *,
    topic: str = "",
    poses: Path | None = None,
    pose_format: str = "tum",
    odom_topic: str = "",
    extrinsic: Path | None = None,
    sensor: str = "hdl32",
    first: int = 0,
    last: int | None = None,
    step: int = 1,
    odometry: Odometry | None = None,
    speeds: Path | None = None,
    speed_topic: str | None = None,
    deskew: Deskew | None = None,
) -> Scene:
    """Scene of the PointCloud2 messages first..last (inclusive) by step of a bag, in bag order, held in memory.

    Scan poses are T_world_body @ ``extrinsic`` (T_body_lidar, default identity) with the body poses from
    ``poses`` or ``odom_topic``; with neither, ``odometry(scans, sensor)`` estimates the lidar poses. Speeds over
    ground from a ``speeds`` file (fact.io.speeds, on the cloud stamps' clock) or a ``speed_topic`` of
    SPEED_TYPES (interpolated at the cloud stamps); that topic must not be ``odom_topic``. ``deskew``
    (fact.io.deskewing) deskews the clouds that have per-point times, at the cloud stamps."""
    speed_topic, deskew = speed_topic or "", as_deskew(deskew)
    check_speed_source(speeds, speed_topic, odom_topic)
    path, model = bag_path(source), get_sensor(sensor)
    bag = read_bag(path, topic, odom_topic, lambda n: frame_indices(n, first, last, step), speed_topic)
    T_world_body, pose_source = body_poses(bag, poses, pose_format, odom_topic)
    scan_v, speed_source = scan_speeds(bag, speeds, speed_topic)
    if T_world_body is None:
        if extrinsic is not None:
            raise FactError("--extrinsic applies to the body poses of --poses or --odom-topic, not to odometry")
        if odometry is None:
            raise FactError("no poses: give --poses, --odom-topic or an odometry method", path)
        est = None
    else:
        est = T_world_body @ (np.eye(4) if extrinsic is None else read_transform(extrinsic))
    meta = {"source": "rosbag", "bag": str(path), "topic": bag.topic, "poses": pose_source,
            "extrinsic": None if extrinsic is None else str(extrinsic), "first": first, "last": last, "step": step}  # fmt: skip
    if speed_source is not None:
        meta["speeds"] = speed_source
    return scene_from_scans(bag.scans, model, poses=est, timestamps=np.asarray(bag.stamps, dtype=np.float64),
                            speeds=scan_v, odometry=odometry, name=path.stem if path.is_file() else path.name,
                            meta=meta, deskew=deskew)  # fmt: skip


# The importer interface (fact.io.importers).
NAME = "rosbag"
SUMMARY = "ROS 1 .bag or ROS 2 bag (sqlite3, mcap): sensor_msgs/PointCloud2 scans, poses from a file or topic."
SOURCE = "ROS 1 .bag file or ROS 2 bag folder"
OPTIONS = (
    Option("topic", str, "", "sensor_msgs/PointCloud2 topic (default: the only one in the bag)"),
    Option("poses", Path | None, None, "body trajectory T_world_body (default: --odom-topic, else odometry)"),
    Option("pose_format", str, "tum", "tum (interpolated at the cloud stamps) or kitti (one pose per kept scan)"),
    Option("odom_topic", str, "", "nav_msgs/Odometry topic of the body poses, interpolated at the cloud stamps"),
    Option("extrinsic", Path | None, None, "T_body_lidar, 4x4 or 3x4 text (default identity)"),
    Option("sensor", str, "hdl32", "sensor preset (`fact sensor list`) or sensor file SENSOR.yaml"),
    Option("first", int, 0, "first cloud index"),
    Option("last", int | None, None, "last cloud index (inclusive)"),
    Option("step", int, 1, "keep every step-th cloud"),
    Option("odometry", str, "icp_p2l", "odometry without --poses or --odom-topic: icp_p2l, gicp or kiss"),
    Option("speeds", Path | None, None, "speeds file (one per scan, or time speed rows on the cloud stamps' clock)"),
    Option(
        "speed_topic",
        str | None,
        None,
        "Odometry or TwistStamped topic of speeds independent of the poses "
        "(wheel odometry, CAN bus), interpolated at the cloud stamps",
    ),
    Option("deskew", bool, False, "deskew clouds by their per-point times (time, t, timestamp or offset_time)"),
)


def read_scene(source: Path, *, odometry: Odometry | None = None, **options: Any) -> Scene:
    """import_rosbag with the command's option names; the odometry runs only without --poses and --odom-topic."""
    return import_rosbag(source, odometry=odometry, **options)
