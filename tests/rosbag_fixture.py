"""Small synthetic ROS bags written with rosbags' own writers (ROS 1 .bag, ROS 2 sqlite3 and mcap).

A body drives with constant velocity and yaw rate (so linear/slerp interpolation between any two of its poses is
exact); its lidar sees planes. Each cloud is 2 rows of points in a padded layout with the fields out of x, y, z
order, a row padding, NaN, (0, 0, 0) and (0, 0, z) points; the odometry topic runs at twice the cloud rate.
Optional speed topics (TwistStamped at 25 Hz, wheel Odometry at 20 Hz, off the cloud stamps) carry the linear
velocity SPEED_DIR * (1 + t - t0), linear in time, so its speed interpolated at a cloud stamp is speed_at exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation

T0_NS = 1_700_000_000_012_300_000  # first cloud stamp, ns
PERIOD_NS = 100_000_000  # 10 Hz
N_SCANS = 6
# intensity, z, ring, x, y, time at offsets 0..24; 4 bytes of padding after t: point_step 36; rows padded by 12 bytes.
LAYOUT = np.dtype({"names": ["intensity", "z", "ring", "x", "y", "t"],
                   "formats": ["<f4", "<f4", "<u2", "<f4", "<f4", "<f8"],
                   "offsets": [0, 4, 8, 12, 16, 24], "itemsize": 36})  # fmt: skip
ROW_PAD = 12
DATATYPE = {"<f4": 7, "<u2": 4, "<f8": 8}
PC2, ODOM, TWIST = "sensor_msgs/msg/PointCloud2", "nav_msgs/msg/Odometry", "geometry_msgs/msg/TwistStamped"
SPEED_DIR = (3.0, 4.0, 1.0)  # body-frame linear velocity at t0, m/s: speed hypot(3, 4) = 5 (z is not over ground)


def seconds(ns: int) -> float:
    """A stamp in seconds as the importer computes it (sec + nanosec * 1e-9)."""
    return ns // 10**9 + (ns % 10**9) * 1e-9


def body_pose(t: float) -> np.ndarray:
    """T_world_body at time t (s): constant velocity, yaw rate about world z, a constant roll."""
    dt = t - seconds(T0_NS)
    T = np.eye(4)
    T[:3, :3] = (Rotation.from_euler("z", 0.3 * dt) * Rotation.from_euler("x", 0.1)).as_matrix()
    T[:3, 3] = [2.0 + 1.5 * dt, -1.0 + 0.4 * dt, 0.5 + 0.05 * dt]
    return T


def velocity(t: float) -> tuple[float, float, float]:
    """The speed topics' body-frame linear velocity at time t (s)."""
    f = 1.0 + t - seconds(T0_NS)
    return tuple(f * c for c in SPEED_DIR)


def speed_at(t: float) -> float:
    """The speed over ground the speed topics carry at time t (s)."""
    return 5.0 * (1.0 + t - seconds(T0_NS))


@dataclass
class Drive:
    """What was written: cloud stamps (ns), all points written per cloud, the valid ones, body poses."""

    stamps_ns: list[int]
    raw: list[np.ndarray]  # (2, W) LAYOUT records as written
    points: list[np.ndarray]  # (N,3) float32: the finite, non-(0,0,0) points in row-major order
    intensity: list[np.ndarray]
    body: np.ndarray  # (n,4,4) T_world_body at the cloud stamps


def planes(rng: np.random.Generator) -> np.ndarray:
    """A few hundred points on a ground plane and two walls, lidar frame."""
    g = np.linspace(-9.0, 9.0, 12)
    gx, gy = np.meshgrid(g, g)
    ground = np.stack([gx.ravel(), gy.ravel(), np.full(gx.size, -1.7)], axis=1)
    a, z = np.meshgrid(np.linspace(-5.0, 5.0, 10), np.linspace(-1.5, 2.0, 6))
    wall1 = np.stack([np.full(a.size, 8.0), a.ravel(), z.ravel()], axis=1)
    wall2 = np.stack([a.ravel(), np.full(a.size, -6.0), z.ravel()], axis=1)
    return np.concatenate([ground, wall1, wall2]) + rng.normal(0, 0.01, (264, 3))


def make_drive(n: int = N_SCANS, seed: int = 0) -> Drive:
    """The clouds and poses of a short drive."""
    rng = np.random.default_rng(seed)
    stamps = [T0_NS + k * PERIOD_NS for k in range(n)]
    raws, pts, inten = [], [], []
    for _ in stamps:
        xyz = planes(rng)
        bad = np.array([[np.nan, 1, 2], [1, np.nan, 2], [np.inf, 0, 0], [0, 0, 0], [0, 0, 0], [np.nan] * 3])
        xyz = np.concatenate([xyz, bad, [[0.0, 0.0, 1.25], [3.0, 0.0, 0.0]]])  # on an axis: kept
        xyz = xyz[rng.permutation(len(xyz))].astype(np.float32)
        rec = np.zeros(len(xyz), LAYOUT)
        rec["x"], rec["y"], rec["z"] = xyz.T
        rec["intensity"] = rng.uniform(0, 100, len(xyz)).astype(np.float32)
        rec["ring"], rec["t"] = np.arange(len(xyz)) % 32, rng.uniform(0, 0.1, len(xyz))
        keep = np.isfinite(xyz).all(axis=1) & (xyz != 0).any(axis=1)
        raws.append(rec.reshape(2, -1))
        pts.append(xyz[keep])
        inten.append(rec["intensity"][keep])
    return Drive(stamps, raws, pts, inten, np.stack([body_pose(seconds(t)) for t in stamps]))


def _header(store, ns: int, frame: str):
    T = store.types
    kw = {"seq": 0} if "seq" in T["std_msgs/msg/Header"].__dataclass_fields__ else {}
    stamp = T["builtin_interfaces/msg/Time"](sec=ns // 10**9, nanosec=ns % 10**9)
    return T["std_msgs/msg/Header"](stamp=stamp, frame_id=frame, **kw)


def cloud_msg(store, ns: int, rec: np.ndarray, fields: list[tuple[str, int, int]] | None = None, bigendian=False):
    """A PointCloud2 of (H, W) records; fields (name, offset, datatype) default to LAYOUT's."""
    T = store.types
    if fields is None:
        fields = [(nm, LAYOUT.fields[nm][1], DATATYPE[LAYOUT.fields[nm][0].str]) for nm in LAYOUT.names]
    h, w = rec.shape
    row_step = w * rec.dtype.itemsize + ROW_PAD
    data = np.zeros((h, row_step), np.uint8)
    data[:, : w * rec.dtype.itemsize] = np.frombuffer(rec.tobytes(), np.uint8).reshape(h, -1)
    pf = [T["sensor_msgs/msg/PointField"](name=nm, offset=o, datatype=d, count=1) for nm, o, d in fields]
    return T[PC2](header=_header(store, ns, "lidar"), height=h, width=w, fields=pf, is_bigendian=bigendian,
                  point_step=rec.dtype.itemsize, row_step=row_step, data=data.ravel(), is_dense=False)  # fmt: skip


def odom_msg(store, ns: int, T_world_body: np.ndarray, linear=(0.0, 0.0, 0.0)):
    """A nav_msgs/Odometry message with the pose T_world_body and the twist's linear velocity."""
    T = store.types
    x, y, z, w = Rotation.from_matrix(T_world_body[:3, :3]).as_quat()
    pose = T["geometry_msgs/msg/Pose"](
        position=T["geometry_msgs/msg/Point"](*T_world_body[:3, 3]),
        orientation=T["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
    )
    v3 = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/Twist"](linear=v3(*linear), angular=v3(0.0, 0.0, 0.0))
    return T[ODOM](
        header=_header(store, ns, "odom"),
        child_frame_id="base_link",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose, covariance=np.zeros(36)),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
    )


def twist_msg(store, ns: int, linear):
    """A geometry_msgs/TwistStamped message with the linear velocity."""
    T = store.types
    v3 = T["geometry_msgs/msg/Vector3"]
    twist = T["geometry_msgs/msg/Twist"](linear=v3(*linear), angular=v3(0.0, 0.0, 0.3))
    return T[TWIST](header=_header(store, ns, "base_link"), twist=twist)


def drive_messages(
    store,
    drive: Drive,
    cloud_topics=("/points",),
    odom_topic: str | None = "/odom",
    twist_topic: str | None = None,
    wheel_topic: str | None = None,
):
    """(topic, msgtype, receive time ns, message) of a drive: clouds received 3 ms after their stamp; with
    ``twist_topic`` / ``wheel_topic`` also the speed topics (TwistStamped / Odometry of velocity())."""
    out = [(tp, PC2, ns + 3_000_000, cloud_msg(store, ns, rec)) for tp in cloud_topics
           for ns, rec in zip(drive.stamps_ns, drive.raw, strict=True)]  # fmt: skip
    if odom_topic:
        for k in range(-1, 2 * len(drive.stamps_ns)):  # 20 Hz, one before the first cloud and one after the last
            ns = T0_NS + k * PERIOD_NS // 2
            out.append((odom_topic, ODOM, ns, odom_msg(store, ns, body_pose(seconds(ns)))))
    end = drive.stamps_ns[-1] + PERIOD_NS
    if twist_topic:  # 25 Hz from 80 ms before the first cloud
        for ns in range(T0_NS - 80_000_000, end, 40_000_000):
            out.append((twist_topic, TWIST, ns + 1_000_000, twist_msg(store, ns, velocity(seconds(ns)))))
    if wheel_topic:  # 20 Hz from 25 ms before the first cloud; the pose is not the body's (wheel odometry drifts)
        for ns in range(T0_NS - 25_000_000, end, 50_000_000):
            out.append((wheel_topic, ODOM, ns, odom_msg(store, ns, np.eye(4), velocity(seconds(ns)))))
    return out


def write_bag(path: Path, kind: str, messages, empty=()) -> Path:
    """Write a bag of kind ros1 (.bag file), sqlite3 or mcap (ROS 2 folder); ``messages(store)`` gives the
    (topic, msgtype, ns, message) to write; ``empty`` (topic, msgtype) topics get no messages."""
    from rosbags.rosbag1 import Writer as Writer1
    from rosbags.rosbag2 import StoragePlugin
    from rosbags.rosbag2 import Writer as Writer2
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC if kind == "ros1" else Stores.ROS2_HUMBLE)
    if kind == "ros1":
        writer, serialize = Writer1(path), store.serialize_ros1
    else:
        plugin = {"sqlite3": StoragePlugin.SQLITE3, "mcap": StoragePlugin.MCAP}[kind]
        writer, serialize = Writer2(path, version=9, storage_plugin=plugin), store.serialize_cdr
    with writer:
        conns = {topic: writer.add_connection(topic, msgtype, typestore=store) for topic, msgtype in empty}
        for topic, msgtype, ns, msg in sorted(messages(store), key=lambda m: m[2]):
            if topic not in conns:
                conns[topic] = writer.add_connection(topic, msgtype, typestore=store)
            writer.write(conns[topic], ns, serialize(msg, msgtype))
    return path
