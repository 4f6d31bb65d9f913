"""Write real ROS bags (ROS 1, ROS 2 sqlite3, MCAP) with rosbags' writers, for the bag tests."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.typesys import Stores, get_typestore

KINDS = ("rosbag1", "ros2", "mcap")
T0_NS = 1_700_000_000_123_456_789


@dataclass
class Topic:
    """A topic to write: ``messages`` yields (stamp_ns, receive_ns, message fields)."""

    name: str
    msgtype: str
    messages: Iterable[tuple[int, int, dict[str, Any]]]


def typestore(kind: str) -> Any:
    return get_typestore(Stores.ROS1_NOETIC if kind == "rosbag1" else Stores.ROS2_HUMBLE)


def bag_name(kind: str) -> str:
    return {"rosbag1": "log.bag", "ros2": "log_ros2", "mcap": "log_mcap"}[kind]


def write_bag(path: Path, kind: str, topics: list[Topic], compression: str | None = None) -> Path:
    """Write the topics (merged in receive-time order) as a bag of ``kind``; returns its path.

    ``compression`` ("bz2" or "lz4", ROS 1 only) compresses the chunks.
    """
    ts = typestore(kind)
    records = []
    for index, topic in enumerate(topics):
        for stamp, receive, fields in topic.messages:
            records.append((receive, index, stamp, fields))
    records.sort(key=lambda r: (r[0], r[1]))
    if kind == "rosbag1":
        writer: Any = Writer1(path)
        if compression:
            writer.set_compression(Writer1.CompressionFormat[compression.upper()])
        serialize = ts.serialize_ros1
    else:
        plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
        writer = Writer2(path, version=9, storage_plugin=plugin)
        serialize = ts.serialize_cdr
    with writer:
        conns = [writer.add_connection(t.name, t.msgtype, typestore=ts) for t in topics]
        for receive, index, stamp, fields in records:
            msgtype = topics[index].msgtype
            msg = make_message(ts, kind, msgtype, stamp, fields)
            writer.write(conns[index], receive, serialize(msg, msgtype))
    if kind == "mcap":
        return next(path.glob("*.mcap"))
    return path


def make_message(ts: Any, kind: str, msgtype: str, stamp_ns: int, fields: dict[str, Any]) -> Any:
    types = ts.types
    time = types["builtin_interfaces/msg/Time"](
        sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000
    )
    frame = fields.get("frame_id", "imu_link")
    if kind == "rosbag1":
        header = types["std_msgs/msg/Header"](seq=0, stamp=time, frame_id=frame)
    else:
        header = types["std_msgs/msg/Header"](stamp=time, frame_id=frame)
    vec = types["geometry_msgs/msg/Vector3"]
    if msgtype == "sensor_msgs/msg/Imu":
        x, y, z, w = fields["q_xyzw"]
        return types[msgtype](
            header=header,
            orientation=types["geometry_msgs/msg/Quaternion"](x=x, y=y, z=z, w=w),
            orientation_covariance=np.asarray(fields["q_cov"], dtype=np.float64),
            angular_velocity=vec(*fields["gyr"]),
            angular_velocity_covariance=np.zeros(9),
            linear_acceleration=vec(*fields["acc"]),
            linear_acceleration_covariance=np.zeros(9),
        )
    if msgtype == "sensor_msgs/msg/MagneticField":
        return types[msgtype](
            header=header,
            magnetic_field=vec(*fields["mag"]),
            magnetic_field_covariance=np.zeros(9),
        )
    if msgtype == "sensor_msgs/msg/Image":
        return types[msgtype](
            header=header,
            height=8,
            width=8,
            encoding="mono8",
            is_bigendian=0,
            step=8,
            data=np.full(64, fields.get("value", 7), dtype=np.uint8),
        )
    raise ValueError(msgtype)


def imu_messages(
    t: np.ndarray,
    gyr: np.ndarray,
    acc: np.ndarray,
    q_wxyz: np.ndarray | None,
    zero_stamps: bool = False,
    frame_id: str = "imu_link",
) -> list[tuple[int, int, dict[str, Any]]]:
    """(stamp, receive, fields) per sample: stamps T0 + t, received 0.5 ms later."""
    out = []
    for k in range(t.shape[0]):
        stamp = T0_NS + round(float(t[k]) * 1e9)
        if q_wxyz is None:
            q, cov = (0.0, 0.0, 0.0, 0.0), [-1.0] + [0.0] * 8
        else:
            w, x, y, z = q_wxyz[k]
            q, cov = (x, y, z, w), [0.01] + [0.0] * 8
        fields = {"q_xyzw": q, "q_cov": cov, "gyr": gyr[k], "acc": acc[k], "frame_id": frame_id}
        out.append((0 if zero_stamps else stamp, stamp + 500_000, fields))
    return out


def mag_messages(t: np.ndarray, mag_tesla: np.ndarray) -> list[tuple[int, int, dict[str, Any]]]:
    out = []
    for k in range(t.shape[0]):
        stamp = T0_NS + round(float(t[k]) * 1e9)
        out.append((stamp, stamp + 300_000, {"mag": mag_tesla[k], "frame_id": "mag_link"}))
    return out


def image_messages(t: np.ndarray) -> list[tuple[int, int, dict[str, Any]]]:
    return [
        (T0_NS + round(float(tk) * 1e9), T0_NS + round(float(tk) * 1e9) + 1000, {"value": k % 250})
        for k, tk in enumerate(t)
    ]
