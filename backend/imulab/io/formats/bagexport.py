"""Write a filtered IMU log back into a ROS bag, as ``<topic>/filtered`` beside the original.

The output is a copy of the input bag of the same kind (ROS 1 ``.bag``; ROS 2 sqlite3 folder;
MCAP, as a folder or a single ``.mcap`` file): every record is copied as it is (images are never
deserialized), and after each kept IMU message a ``sensor_msgs/msg/Imu`` with the same header,
receive time and orientation is written on ``<topic>/filtered``, its ``angular_velocity`` (rad/s)
and ``linear_acceleration`` (m/s^2) taken from the filtered log, row for row.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path
from typing import Any

import numpy as np
from rosbags.interfaces import Connection, MessageDefinitionFormat
from rosbags.rosbag1 import Writer as Writer1
from rosbags.rosbag1 import WriterError as Writer1Error
from rosbags.rosbag2 import StoragePlugin
from rosbags.rosbag2 import Writer as Writer2
from rosbags.rosbag2 import WriterError as Writer2Error

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.formats import rosbag as rb

#: Output names that ask for a bag (the input decides the kind; a ROS 2 folder has no suffix).
BAG_SUFFIXES = (".bag", ".mcap")


def is_bag_export(source: str | Path, output: str | Path) -> bool:
    """True when ``output`` asks for a bag: a ``.bag`` / ``.mcap`` name, or a name without a
    suffix when ``source`` is a ROS 2 bag folder.

    Raises
    ------
    InputError
        A bag output for an input that is not a bag of that kind.
    """
    source, output = Path(source), Path(output)
    suffix = output.suffix.lower()
    is_folder_bag = source.is_dir() or source.name == "metadata.yaml"
    if suffix not in BAG_SUFFIXES and not (suffix == "" and is_folder_bag):
        return False
    kind = rb.bag_kind(source) or "not a bag"
    wanted = {".bag": "rosbag1", ".mcap": "mcap"}.get(suffix, kind)
    if kind != wanted or kind == "not a bag":
        raise InputError(
            f"-o {output.name}: a {wanted} output needs a {wanted} input, got {source.name} "
            f"({kind}); bags are written in the kind they were read from"
        )
    return True


def write_filtered_bag(source: Path, output: Path, log: ImuLog, topic: str | None = None) -> Path:
    """Copy bag ``source`` to ``output`` with the filtered IMU on ``<topic>/filtered``.

    Parameters
    ----------
    source, output:
        The bag read and the bag written (same kind; ``output`` must not exist).
    log:
        The filtered log, one row per kept message of ``topic`` (as :func:`rosbag.read_streams`
        read it): gyr (n, 3) rad/s and acc (n, 3) m/s^2.
    topic:
        The IMU topic; default ``log.mapping["imu_topic"]``.

    Returns
    -------
    Path
        The bag written (a ``.bag`` or ``.mcap`` file, or a ROS 2 folder).

    Raises
    ------
    InputError
        Output exists, the log does not match the topic's messages, the topic is unknown.
    """
    source, output = Path(source), Path(output)
    topic = topic or log.mapping.get("imu_topic")
    if not topic or log.gyr is None or log.acc is None:
        raise InputError("bag export needs a log read from a bag topic, with acc and gyr")
    if output.exists():
        raise InputError(f"-o {output}: exists already; bags are never overwritten")
    kind = rb.bag_kind(source)
    if kind is None:
        raise InputError(f"{source.name}: not a ROS bag, so no bag can be written from it")
    with rb.bag_path(source) as opened, rb.open_bag(opened, source.name) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        if not conns:
            raise InputError(f"{source.name}: no topic {topic!r} to write beside")
        kept = rb.read_topic(reader, conns).index
        if kept.size != log.n:
            raise InputError(
                f"{source.name}: the log has {log.n} samples, topic {topic} {kept.size} messages"
            )
        target = (
            output.parent / (output.stem + ".imulab-tmp") if output.suffix == ".mcap" else output
        )
        _copy_with_filtered(reader, kind, target, topic, kept, (log.gyr, log.acc))
    if output.suffix == ".mcap":
        shutil.move(str(next(target.glob("*.mcap"))), output)
        shutil.rmtree(target)
    return output


def _writer(kind: str, path: Path) -> Any:
    if kind == "rosbag1":
        return Writer1(path)
    plugin = StoragePlugin.MCAP if kind == "mcap" else StoragePlugin.SQLITE3
    return Writer2(path, version=9, storage_plugin=plugin)


def _add_copy(writer: Any, kind: str, conn: Connection, typestore: Any) -> Connection:
    """The same connection in the new bag (definition and QoS copied when the bag has them)."""
    has_def = conn.msgdef.format != MessageDefinitionFormat.NONE and bool(conn.digest)
    if kind == "rosbag1":
        ext: Any = conn.ext
        if has_def:
            return writer.add_connection(
                conn.topic, conn.msgtype, msgdef=conn.msgdef.data, md5sum=conn.digest,
                callerid=ext.callerid, latching=ext.latching,
            )  # fmt: skip
        return writer.add_connection(conn.topic, conn.msgtype, typestore=typestore)
    ext = conn.ext
    common = {
        "serialization_format": ext.serialization_format,
        "offered_qos_profiles": ext.offered_qos_profiles,
    }
    if has_def:
        return writer.add_connection(
            conn.topic, conn.msgtype, msgdef=conn.msgdef.data, rihs01=conn.digest, **common
        )
    return writer.add_connection(conn.topic, conn.msgtype, typestore=typestore, **common)


def _copy_with_filtered(
    reader: Any,
    kind: str,
    target: Path,
    topic: str,
    kept: np.ndarray,
    gyr_acc: tuple[np.ndarray, np.ndarray],
) -> None:
    """Copy every record to ``target``, adding the filtered message after each kept IMU one."""
    gyr, acc = gyr_acc
    typestore = reader.typestore
    serialize = typestore.serialize_ros1 if kind == "rosbag1" else typestore.serialize_cdr
    vector3 = typestore.types["geometry_msgs/msg/Vector3"]
    row_of = np.full(int(kept[-1]) + 1, -1, dtype=np.int64)
    row_of[kept] = np.arange(kept.size)
    try:
        with _writer(kind, target) as writer:
            copies = {c.id: _add_copy(writer, kind, c, typestore) for c in reader.connections}
            if any(c.topic == f"{topic}/filtered" for c in reader.connections):
                raise InputError(f"the bag holds {topic}/filtered already")
            filtered = writer.add_connection(f"{topic}/filtered", rb.IMU_TYPE, typestore=typestore)
            position = 0
            for conn, timestamp, raw in reader.messages():
                writer.write(copies[conn.id], timestamp, raw)
                if conn.topic != topic:
                    continue
                row = int(row_of[position]) if position < row_of.size else -1
                position += 1
                if row < 0:
                    continue
                msg = reader.deserialize(raw, rb.IMU_TYPE)
                new = dataclasses.replace(
                    msg,
                    angular_velocity=vector3(*map(float, gyr[row])),
                    linear_acceleration=vector3(*map(float, acc[row])),
                )
                writer.write(filtered, timestamp, serialize(new, rb.IMU_TYPE))
    except (Writer1Error, Writer2Error, OSError) as exc:
        raise InputError(f"-o {target.name}: the bag cannot be written ({exc})") from None
