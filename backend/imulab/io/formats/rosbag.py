"""ROS bags: ROS 1 ``.bag``, ROS 2 ``.db3`` (a bag folder, a zipped one, or the file) and MCAP.

Read with ``rosbags`` (pure Python, no ROS install). ``sensor_msgs/msg/Imu`` gives the gyro
(``angular_velocity``, rad/s), the accelerometer (``linear_acceleration``, m/s^2) and, when the
driver fills it (``orientation_covariance[0] != -1`` and the quaternion is not all zero), the
reference orientation (ROS x, y, z, w reordered to w, x, y, z). ``sensor_msgs/msg/MagneticField``
gives the magnetometer (tesla, converted to uT) on its own topic and rate. REP-103 frames are
already FLU body and ENU earth, so nothing is rotated.

Time base: ``header.stamp``; when a topic's stamps are zero, the bag's receive time is used with a
warning. Messages whose stamp does not increase are dropped with a warning (at most 1 %).

Topics: by default the ``Imu`` topic with the most messages, and the ``MagneticField`` topic of
the same device (the longest shared namespace, e.g. ``/imu/data`` and ``/imu/mag``; or the only
one when the bag has one IMU and one magnetometer topic). ``LoadOptions.topics`` overrides both.

Multi-rate: the magnetometer keeps its own time base in :class:`BagStreams` (``mag.stamp_ns``, its
real update instants, for per-stream analysis); the :class:`ImuLog` has one time base, so the
magnetometer is aligned to the IMU stamps by the nearest previous held value (sample and hold,
no interpolation, no invented values; IMU samples before the first magnetometer message hold the
first one, with a warning).

Streaming: messages are read topic by topic through the reader's connection filter, so other
topics (camera images) are never deserialized; fixed-layout messages are decoded in batches of
``BATCH`` raw buffers straight into arrays (a per-message deserializer is the fallback), so the
memory is the output arrays plus one batch.
"""

from __future__ import annotations

import itertools
import sqlite3
import struct
import tempfile
import zipfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Connection
from rosbags.rosbag1 import ReaderError as Ros1ReaderError
from rosbags.rosbag2 import ReaderError as Ros2ReaderError
from rosbags.typesys import Stores, TypesysError, get_typestore

from imulab.core.log import ImuLog
from imulab.core.rows import rows_finite, rows_zero
from imulab.errors import InputError, TooManySamples, one_line
from imulab.io.formats import LoadOptions, LogFormat, StreamInfo, register
from imulab.io.formats.align import hold, increasing, update_indices

IMU_TYPE = "sensor_msgs/msg/Imu"
MAG_TYPE = "sensor_msgs/msg/MagneticField"
#: Raw messages decoded together (bounds the memory beside the output arrays).
BATCH = 8192
#: Fewest IMU messages a log may have (the loader's MIN_SAMPLES).
MIN_MESSAGES = 10
#: The options when none are given (choose topics by default, no row limit).
DEFAULTS = LoadOptions()
#: Largest share of messages that may be dropped for a non-increasing stamp.
MAX_DROPPED = 0.01
#: Largest uncompressed size of a zipped ROS 2 bag folder (bytes).
MAX_ZIP_BYTES = 8 << 30

#: A callback ``progress(done, total)`` in messages of the topics being read.
Progress = Callable[[int, int], None]

_ERRORS = (
    AnyReaderError,
    Ros1ReaderError,
    Ros2ReaderError,
    sqlite3.Error,
    struct.error,
    EOFError,
    KeyError,
    IndexError,
    ValueError,
    OSError,
    # a damaged bag: rosbags' assertions on a record, lz4's frame errors, a corrupted length
    # (an allocation far past the file)
    AssertionError,
    RuntimeError,
    MemoryError,
    OverflowError,
)


def _said(exc: BaseException) -> str:
    """A reader's message on one line of at most 200 characters."""
    return one_line(exc, 200)


@contextmanager
def _readable(name: str) -> Iterator[None]:
    """Turn a reader's failure on a damaged bag, where no step names it more closely, into an
    InputError naming the file (the InputErrors raised inside pass unchanged)."""
    try:
        yield
    except InputError:
        raise
    except _ERRORS as exc:
        detail = f"{type(exc).__name__}: {_said(exc)}"
        raise InputError(f"{name}: the bag is damaged and cannot be read ({detail})") from None


# Number of float64 fields after the header, per message type, and their column ranges.
_N_DOUBLES = {IMU_TYPE: 37, MAG_TYPE: 12}
_IMU_COLUMNS = {"q_xyzw": (0, 4), "q_cov0": (4, 5), "gyr": (13, 16), "acc": (25, 28)}
_MAG_COLUMNS = {"mag": (0, 3)}


@dataclass(frozen=True)
class TopicArrays:
    """One topic read to arrays.

    Attributes:
        topic: the topic name.
        msgtype: ``sensor_msgs/msg/Imu`` or ``sensor_msgs/msg/MagneticField``.
        stamp_ns: (n,) int64 time of each kept message in ns (``header.stamp``, or the receive
            time when the stamps are zero), strictly increasing.
        receive_ns: (n,) int64 the bag's receive (record) time of each kept message in ns.
        index: (n,) int64 position of each kept message in the topic (dropped ones are absent).
        values: Imu: ``gyr`` (n, 3) rad/s, ``acc`` (n, 3) m/s^2, ``q_xyzw`` (n, 4) as written,
            ``q_cov0`` (n, 1) orientation_covariance[0]; MagneticField: ``mag`` (n, 3) tesla.
        frame_id: ``header.frame_id`` of the first message.
        warnings: notes about this topic (time base, dropped messages).
    """

    topic: str
    msgtype: str
    stamp_ns: np.ndarray
    receive_ns: np.ndarray
    index: np.ndarray
    values: dict[str, np.ndarray]
    frame_id: str
    warnings: tuple[str, ...]


@dataclass(frozen=True)
class BagStreams:
    """Everything read from a bag: the per-stream arrays and the one-time-base :class:`ImuLog`.

    Attributes:
        kind: ``"rosbag1"``, ``"ros2"`` or ``"mcap"``.
        imu: the IMU topic's arrays.
        mag: the magnetometer topic's arrays on their own time base, or None.
        log: the ImuLog (mag aligned to the IMU stamps by sample and hold).
    """

    kind: str
    imu: TopicArrays
    mag: TopicArrays | None
    log: ImuLog


# -- recognizing the files --------------------------------------------------------------------


def _sniff_ros1(head: bytes, name: str) -> bool:
    return head.startswith(b"#ROSBAG V2.0")


def _sniff_mcap(head: bytes, name: str) -> bool:
    return head.startswith(b"\x89MCAP0\r\n")


def _sniff_ros2(head: bytes, name: str) -> bool:
    lower = name.lower()
    if head.startswith(b"SQLite format 3\x00"):
        return lower.endswith(".db3")
    if lower.endswith("metadata.yaml"):
        return b"rosbag2_bagfile_information" in head
    return head.startswith(b"PK\x03\x04") and any(
        PurePosixPath(entry).name == "metadata.yaml" or entry.endswith((".db3", ".mcap"))
        for entry in _zip_head_names(head)
    )


def _zip_head_names(head: bytes) -> list[str]:
    """File names of the zip local headers that lie wholly inside ``head``."""
    names, offset = [], 0
    while head[offset : offset + 4] == b"PK\x03\x04" and offset + 30 <= len(head):
        (size,) = struct.unpack_from("<I", head, offset + 18)
        n_name, n_extra = struct.unpack_from("<2H", head, offset + 26)
        start = offset + 30
        names.append(head[start : start + n_name].decode("utf-8", "replace"))
        offset = start + n_name + n_extra + size
    return names


def bag_kind(path: Path) -> str | None:
    """``"rosbag1"``, ``"ros2"`` or ``"mcap"`` from the bag's name and first bytes, else None."""
    path = Path(path)
    if path.is_dir() or path.name == "metadata.yaml":
        folder = path if path.is_dir() else path.parent
        if not (folder / "metadata.yaml").is_file():
            return None
        return "mcap" if any(folder.glob("*.mcap")) else "ros2"
    try:
        with path.open("rb") as f:
            head = f.read(65536)
    except OSError:
        return None
    for kind, sniff in (("rosbag1", _sniff_ros1), ("mcap", _sniff_mcap), ("ros2", _sniff_ros2)):
        if sniff(head, path.name):
            return kind
    return None


# -- opening ----------------------------------------------------------------------------------


@contextmanager
def bag_path(path: Path) -> Iterator[Path]:
    """The path ``rosbags`` opens: the folder of a ``metadata.yaml``, an unzipped ROS 2 folder."""
    path = Path(path)
    if path.name == "metadata.yaml":
        yield path.parent
    elif path.is_file() and zipfile.is_zipfile(path):
        with tempfile.TemporaryDirectory(prefix="imulab-bag-") as tmp:
            yield _unzip_bag(path, Path(tmp))
    else:
        yield path


def _unzip_bag(path: Path, into: Path) -> Path:
    """Extract a zipped ROS 2 bag folder into ``into``; the folder holding metadata.yaml."""
    try:
        with zipfile.ZipFile(path) as zf:
            members = [m for m in zf.infolist() if not m.is_dir()]
            if sum(m.file_size for m in members) > MAX_ZIP_BYTES:
                raise InputError(
                    f"{path.name}: unzips to more than {MAX_ZIP_BYTES} bytes (the limit)", 413
                )
            metas = [m for m in members if PurePosixPath(m.filename).name == "metadata.yaml"]
            if len(metas) != 1:
                raise InputError(
                    f"{path.name}: a zipped ROS 2 bag needs exactly one metadata.yaml, "
                    f"found {len(metas)}"
                )
            folder = PurePosixPath(metas[0].filename).parent
            for m in members:
                if PurePosixPath(m.filename).parent == folder:
                    target = into / PurePosixPath(m.filename).name
                    with zf.open(m) as src, target.open("wb") as dst:
                        dst.write(src.read())
    except (zipfile.BadZipFile, OSError, EOFError) as exc:
        raise InputError(f"{path.name}: the zip cannot be read ({_said(exc)})") from None
    return into


@contextmanager
def open_bag(path: Path, name: str) -> Iterator[AnyReader]:
    """An open ``AnyReader`` on ``path``; every reader failure becomes one InputError."""
    store = Stores.ROS1_NOETIC if bag_kind(path) == "rosbag1" else Stores.ROS2_HUMBLE
    reader = AnyReader([path], default_typestore=get_typestore(store))
    try:
        reader.open()
    except (KeyError, TypesysError) as exc:
        raise InputError(
            f"{name}: a message definition in the bag cannot be used (unknown type {_said(exc)})"
        ) from None
    except _ERRORS as exc:
        raise InputError(_explain(name, exc, path)) from None
    try:
        yield reader
    finally:
        reader.close()


def _explain(name: str, exc: BaseException, path: Path) -> str:
    """One line saying what is wrong with the bag (temporary paths replaced by the name)."""
    text = _said(exc) or type(exc).__name__
    for shown in (str(path), str(path.parent)):
        text = text.replace(shown, name)
    if "not indexed" in text:
        return f"{name}: the bag is not indexed (its recording was cut off); run `rosbag reindex`"
    if "index looks damaged" in text:
        return (
            f"{name}: the bag is truncated or damaged (the index at its end cannot be read); "
            "`rosbag reindex` may recover it"
        )
    if "end magic" in text or "malformed" in text:
        return f"{name}: the file is truncated or damaged ({text})"
    if "hash mismatch" in text or "definition" in text.lower():
        return f"{name}: a message definition in the bag cannot be used ({text})"
    return f"{name}: not a readable ROS bag ({text})"


# -- choosing topics --------------------------------------------------------------------------


def _topics(reader: AnyReader) -> dict[str, list[Connection]]:
    out: dict[str, list[Connection]] = {}
    for conn in reader.connections:
        out.setdefault(conn.topic, []).append(conn)
    return out


def _kind_of(msgtype: str) -> str:
    if msgtype == IMU_TYPE:
        return "imu"
    if msgtype == MAG_TYPE:
        return "mag"
    return "other"


def _count(conns: Sequence[Connection]) -> int:
    return int(sum(c.msgcount for c in conns))


def _namespace_overlap(a: str, b: str) -> int:
    """Number of leading namespace components ``a`` and ``b`` share (``/imu/data``, ``/imu/mag``
    share 1)."""
    pa, pb = a.strip("/").split("/")[:-1], b.strip("/").split("/")[:-1]
    n = 0
    for x, y in zip(pa, pb, strict=False):
        if x != y:
            break
        n += 1
    return n


def _listing(topics: dict[str, list[Connection]]) -> str:
    return ", ".join(f"{t} ({conns[0].msgtype})" for t, conns in sorted(topics.items())) or "none"


def choose_topics(
    topics: dict[str, list[Connection]],
    wanted: Sequence[str],
    name: str,
    frame_of: Callable[[str], str] | None = None,
) -> tuple[str, str | None, list[str]]:
    """The IMU topic, the magnetometer topic (or None) and notes, by default or from ``wanted``.

    The magnetometer of the IMU's device: the longest shared namespace; else the one whose
    ``header.frame_id`` (``frame_of(topic)``, the first message's) is the IMU's; else the only
    one when the bag has one IMU and one magnetometer topic.

    Raises
    ------
    InputError
        A wanted topic the bag does not hold (the message lists those it holds), a wanted topic
        of another type, or a bag without a ``sensor_msgs/msg/Imu`` topic.
    """
    imus = {t: c for t, c in topics.items() if _kind_of(c[0].msgtype) == "imu"}
    mags = {t: c for t, c in topics.items() if _kind_of(c[0].msgtype) == "mag"}
    imu, mag = _wanted(topics, wanted, name)
    notes: list[str] = []
    if imu is None:
        if not imus:
            raise InputError(f"{name}: no {IMU_TYPE} topic in the bag; topics: {_listing(topics)}")
        imu = min(imus, key=lambda t: (-_count(imus[t]), t))
        if len(imus) > 1:
            notes.append(f"IMU topic {imu} chosen (most messages) among {', '.join(sorted(imus))}")
    if mag is None and mags and not any(t in mags for t in wanted):
        mag = _matching_mag(imu, mags, len(imus), frame_of)
        if mag is None:
            notes.append(
                f"magnetometer topics {', '.join(sorted(mags))} not matched to {imu}; "
                "name one with topics to read it"
            )
    return imu, mag, notes


def _wanted(
    topics: dict[str, list[Connection]], wanted: Sequence[str], name: str
) -> tuple[str | None, str | None]:
    imu = mag = None
    for topic in wanted:
        if topic not in topics:
            raise InputError(
                f"{name}: no topic {topic!r} in the bag; topics: {_listing(topics)}", 404
            )
        kind = _kind_of(topics[topic][0].msgtype)
        if kind == "other":
            raise InputError(
                f"{name}: topic {topic} is {topics[topic][0].msgtype}, expected {IMU_TYPE} or "
                f"{MAG_TYPE}"
            )
        if (imu if kind == "imu" else mag) is not None:
            raise InputError(f"{name}: give one {kind} topic, got two ({topic})")
        imu, mag = (topic, mag) if kind == "imu" else (imu, topic)
    return imu, mag


def _matching_mag(
    imu: str,
    mags: dict[str, list[Connection]],
    n_imus: int,
    frame_of: Callable[[str], str] | None,
) -> str | None:
    best = min(mags, key=lambda t: (-_namespace_overlap(imu, t), -_count(mags[t]), t))
    if _namespace_overlap(imu, best) > 0:
        return best
    if frame_of is not None and frame_of(imu):
        same = sorted(
            (t for t in mags if frame_of(t) == frame_of(imu)), key=lambda t: (-_count(mags[t]), t)
        )
        if same:
            return same[0]
    return best if len(mags) == 1 and n_imus == 1 else None


# -- decoding ---------------------------------------------------------------------------------


def _fast_decode(raws: list[bytes], msgtype: str, cdr: bool) -> dict[str, np.ndarray] | None:
    """Decode same-layout raw messages straight into arrays, or None (then deserialize).

    Layout (ROS 1): seq u32, stamp sec u32, nsec u32, frame_id (u32 length + bytes), then the
    float64 fields packed. CDR (ROS 2, little endian): 4-byte encapsulation header, sec i32,
    nsec u32, frame_id (u32 length with the NUL + bytes), float64 fields aligned to 8 bytes
    (alignment counted after the encapsulation header).
    """
    size = len(raws[0])
    if len(set(map(len, raws))) != 1:
        return None
    buf = np.frombuffer(b"".join(raws), dtype=np.uint8).reshape(len(raws), size)
    return decode_rows(buf, msgtype, cdr)


def decode_rows(buf: np.ndarray, msgtype: str, cdr: bool) -> dict[str, np.ndarray] | None:
    """:func:`_fast_decode` on an (m, size) uint8 array of same-size messages, or None."""
    size = buf.shape[1]
    sec_at, len_at = (4, 12)
    if cdr and not (np.all(buf[:, 0] == 0) and np.all(buf[:, 1] == 1)):
        return None
    strlen = _u32(buf, len_at)
    if strlen.size == 0 or np.any(strlen != strlen[0]) or 16 + int(strlen[0]) > size:
        return None
    end = 16 + int(strlen[0])
    start = 4 + (((end - 4) + 7) // 8) * 8 if cdr else end
    n_doubles = _N_DOUBLES[msgtype]
    if start + 8 * n_doubles != size:
        return None
    doubles = np.ascontiguousarray(buf[:, start:]).view("<f8")
    sec = _u32(buf, sec_at).astype(np.int64)
    if cdr:
        sec = np.where(sec >= 2**31, sec - 2**32, sec)
    out = {"stamp_ns": sec * 1_000_000_000 + _u32(buf, sec_at + 4).astype(np.int64)}
    columns = _IMU_COLUMNS if msgtype == IMU_TYPE else _MAG_COLUMNS
    for key, (a, b) in columns.items():
        out[key] = doubles[:, a:b].copy()
    return out


def _u32(buf: np.ndarray, at: int) -> np.ndarray:
    return np.ascontiguousarray(buf[:, at : at + 4]).view("<u4")[:, 0]


def _ros1_indexed(
    reader: AnyReader, conns: list[Connection], progress: Progress | None, done: int, total: int
) -> tuple[dict[str, np.ndarray], np.ndarray] | None:
    """ROS 1 only: decode a topic chunk by chunk from the bag index, without a per-message loop.

    The index (already read by rosbags when the bag opened) gives each message's receive time,
    chunk and offset; each chunk holding the topic is decompressed once and its message records
    (u32 header length, header, u32 data length, data) are gathered with numpy. Returns
    (values with ``stamp_ns``, receive times in ns), or None when the records do not all share
    one layout (then the generic reader runs).
    """
    subs: Sequence[Any] = getattr(reader, "readers", ())
    if reader.is2 or len(subs) != 1 or not hasattr(subs[0], "indexes"):
        return None
    bag = subs[0]
    n = sum(len(bag.indexes[c.id]) for c in conns)
    if n == 0:
        return None
    flat = itertools.chain.from_iterable(e for c in conns for e in bag.indexes[c.id])
    entries = np.fromiter(flat, dtype=np.int64, count=3 * n).reshape(n, 3)  # time, chunk, offset
    entries = entries[np.argsort(entries[:, 0], kind="stable")]
    out: dict[str, np.ndarray] = {}
    by_chunk = np.argsort(entries[:, 1], kind="stable")
    starts = np.flatnonzero(np.diff(entries[by_chunk, 1], prepend=-1))
    for count, (a, b) in enumerate(zip(starts, [*starts[1:], n], strict=True), start=1):
        rows = by_chunk[a:b]
        decoded = _ros1_chunk(bag, int(entries[rows[0], 1]), entries[rows, 2], conns[0].msgtype)
        if decoded is None:
            return None
        for key, value in decoded.items():
            if key not in out:
                out[key] = np.empty((n, *value.shape[1:]), dtype=value.dtype)
            out[key][rows] = value
        if progress is not None and count % 16 == 0:
            progress(done + int(b), total)
    return out, entries[:, 0].copy()


def _ros1_chunk(
    bag: Any, pos: int, offsets: np.ndarray, msgtype: str
) -> dict[str, np.ndarray] | None:
    """Decode the message records at ``offsets`` of one ROS 1 chunk, or None (other layout)."""
    chunk = bag.chunks[pos]
    bag.bio.seek(chunk.datapos)
    data = np.frombuffer(chunk.decompressor(bag.bio.read(chunk.datasize)), dtype=np.uint8)
    four = np.arange(4)
    if offsets.size == 0 or int(offsets.max()) + 8 > data.size:
        return None
    hlen = data[offsets[:, None] + four].copy().view("<u4")[:, 0].astype(np.int64)
    if np.any(hlen != hlen[0]) or not _is_message_header(data, int(offsets[0]), int(hlen[0])):
        return None
    op_at = _op_offset(data, int(offsets[0]), int(hlen[0]))
    if op_at is None or np.any(data[offsets + op_at] != 2):
        return None
    start = offsets + 4 + hlen
    if int(start.max()) + 4 > data.size:
        return None
    dlen = data[start[:, None] + four].copy().view("<u4")[:, 0].astype(np.int64)
    if np.any(dlen != dlen[0]) or int(start.max()) + 4 + int(dlen[0]) > data.size:
        return None
    windows = np.lib.stride_tricks.sliding_window_view(data, int(dlen[0]))
    return decode_rows(windows[start + 4], msgtype, cdr=False)


def _is_message_header(data: np.ndarray, offset: int, hlen: int) -> bool:
    return hlen > 0 and offset + 4 + hlen <= data.size


def _op_offset(data: np.ndarray, offset: int, hlen: int) -> int | None:
    """Offset (from the record start) of the ``op`` value in a record header, or None."""
    at, end = offset + 4, offset + 4 + hlen
    header = data[at:end].tobytes()
    i = 0
    while i + 4 <= len(header):
        (n,) = struct.unpack_from("<I", header, i)
        field = header[i + 4 : i + 4 + n]
        if field.startswith(b"op="):
            return 4 + i + 4 + 3
        i += 4 + n
    return None


def _slow_decode(
    reader: AnyReader, raws: list[bytes], msgtype: str, topic: str, first: int
) -> dict[str, np.ndarray]:
    """Deserialize each message (any layout); the fallback of :func:`_fast_decode`."""
    rows: dict[str, list[Any]] = {"stamp_ns": []}
    for i, raw in enumerate(raws):
        try:
            msg = reader.deserialize(raw, msgtype)
        except (AnyReaderError, *_ERRORS) as exc:
            raise InputError(
                f"{topic}: message {first + i} cannot be decoded ({_said(exc)})"
            ) from None
        for key, value in _fields(msg, msgtype).items():
            rows.setdefault(key, []).append(value)
    return {
        k: np.asarray(v, dtype=np.int64 if k == "stamp_ns" else np.float64) for k, v in rows.items()
    }


def _fields(msg: Any, msgtype: str) -> dict[str, Any]:
    stamp = msg.header.stamp
    out: dict[str, Any] = {"stamp_ns": int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)}
    if msgtype == IMU_TYPE:
        o, w, a = msg.orientation, msg.angular_velocity, msg.linear_acceleration
        out["q_xyzw"] = (o.x, o.y, o.z, o.w)
        out["q_cov0"] = (float(msg.orientation_covariance[0]),)
        out["gyr"] = (w.x, w.y, w.z)
        out["acc"] = (a.x, a.y, a.z)
    else:
        m = msg.magnetic_field
        out["mag"] = (m.x, m.y, m.z)
    return out


def _frame_lookup(reader: AnyReader, topics: dict[str, list[Connection]]) -> Callable[[str], str]:
    """topic -> the first message's ``header.frame_id`` (read once per topic, when asked)."""
    cache: dict[str, str] = {}

    def frame_of(topic: str) -> str:
        if topic not in cache:
            cache[topic] = _first_frame_id(reader, topics[topic])
        return cache[topic]

    return frame_of


def _first_frame_id(reader: AnyReader, conns: list[Connection]) -> str:
    for _, _, raw in reader.messages(connections=conns):
        return _frame_id(reader, raw, conns[0].msgtype)
    return ""


def _frame_id(reader: AnyReader, raw: bytes, msgtype: str) -> str:
    try:
        return str(reader.deserialize(raw, msgtype).header.frame_id)  # type: ignore[attr-defined]
    except (AnyReaderError, *_ERRORS):
        return ""


def read_topic(
    reader: AnyReader,
    conns: list[Connection],
    progress: Progress | None = None,
    done: int = 0,
    total: int = 0,
) -> TopicArrays:
    """Read one topic's messages (and only those) to arrays; see :class:`TopicArrays`.

    Raises
    ------
    InputError
        A message that cannot be decoded, non-finite values, or too many non-increasing stamps.
    """
    topic, msgtype = conns[0].topic, conns[0].msgtype
    cdr = reader.is2
    try:
        indexed = _ros1_indexed(reader, conns, progress, done, total)
    except _ERRORS as exc:
        raise InputError(f"{topic}: the bag's chunks cannot be read ({_said(exc)})") from None
    if indexed is not None:
        values, receive_ns = indexed
        if progress is not None:
            progress(done + receive_ns.size, total)
        frame_id = _first_frame_id(reader, conns)
        return _time_base(topic, msgtype, values, receive_ns, frame_id)
    parts: list[dict[str, np.ndarray]] = []
    receive: list[np.ndarray] = []
    raws: list[bytes] = []
    times: list[int] = []
    frame_id = ""
    n_read = 0
    try:
        for _, timestamp, raw in reader.messages(connections=conns):
            raws.append(raw)
            times.append(timestamp)
            if len(raws) == BATCH:
                if not frame_id:
                    frame_id = _frame_id(reader, raws[0], msgtype)
                parts.append(_decode(reader, raws, msgtype, topic, cdr, n_read))
                receive.append(np.asarray(times, dtype=np.int64))
                n_read += len(raws)
                raws, times = [], []
                if progress is not None:
                    progress(done + n_read, total)
    except _ERRORS as exc:
        raise InputError(
            f"{topic}: the bag ends or breaks after {n_read + len(raws)} messages ({_said(exc)})"
        ) from None
    if raws:
        frame_id = frame_id or _frame_id(reader, raws[0], msgtype)
        parts.append(_decode(reader, raws, msgtype, topic, cdr, n_read))
        receive.append(np.asarray(times, dtype=np.int64))
        n_read += len(raws)
    if progress is not None:
        progress(done + n_read, total)
    if not parts:
        raise InputError(f"{topic}: the topic holds no messages")
    values = {k: np.concatenate([p[k] for p in parts]) for k in parts[0]}
    return _time_base(topic, msgtype, values, np.concatenate(receive), frame_id)


def _decode(
    reader: AnyReader, raws: list[bytes], msgtype: str, topic: str, cdr: bool, first: int
) -> dict[str, np.ndarray]:
    fast = _fast_decode(raws, msgtype, cdr)
    return fast if fast is not None else _slow_decode(reader, raws, msgtype, topic, first)


def _time_base(
    topic: str,
    msgtype: str,
    values: dict[str, np.ndarray],
    receive_ns: np.ndarray,
    frame_id: str,
) -> TopicArrays:
    """Choose header stamps or receive times, drop non-increasing stamps, check finiteness."""
    warnings: list[str] = []
    stamp = values.pop("stamp_ns")
    if np.any(stamp <= 0):
        warnings.append(f"{topic}: header stamps are zero; the bag's receive time is used")
        stamp = receive_ns.copy()
    keep = increasing(stamp)
    n_drop = int(stamp.size - np.count_nonzero(keep))
    if n_drop > MAX_DROPPED * stamp.size:
        first = int(np.flatnonzero(~keep)[0])
        raise InputError(
            f"{topic}: time goes back at message {first} ({n_drop} of {stamp.size} messages "
            "do not increase)"
        )
    if n_drop:
        warnings.append(f"{topic}: {n_drop} messages with a non-increasing stamp dropped")
    index = np.flatnonzero(keep)
    values = {k: v[keep] for k, v in values.items()}
    for key in ("gyr", "acc", "mag"):
        if key in values and not np.all(np.isfinite(values[key])):
            row = int(index[np.flatnonzero(~np.all(np.isfinite(values[key]), axis=1))[0]])
            raise InputError(f"{topic}: message {row} holds a non-finite {key} value")
    return TopicArrays(
        topic, msgtype, stamp[keep], receive_ns[keep], index, values, frame_id, tuple(warnings)
    )


# -- building the log -------------------------------------------------------------------------


def _reference(imu: TopicArrays) -> np.ndarray | None:
    """(n, 4) wxyz from a driver that fills the orientation; NaN rows where it does not."""
    q_xyzw, cov0 = imu.values["q_xyzw"], imu.values["q_cov0"][:, 0]
    filled = (cov0 != -1.0) & ~rows_zero(q_xyzw) & rows_finite(q_xyzw)
    if not np.any(filled):
        return None
    q = q_xyzw[:, [3, 0, 1, 2]]
    norm = np.linalg.norm(q, axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        q = q / norm
    q[~filled] = np.nan
    return q


def build_log(imu: TopicArrays, mag: TopicArrays | None, name: str) -> ImuLog:
    """The :class:`ImuLog` of one IMU topic and an optional magnetometer topic (held)."""
    if imu.stamp_ns.size < MIN_MESSAGES:
        raise InputError(
            f"{name}: topic {imu.topic} has {imu.stamp_ns.size} messages, need {MIN_MESSAGES}"
        )
    t = (imu.stamp_ns - imu.stamp_ns[0]).astype(np.float64) * 1e-9
    warnings = list(imu.warnings)
    mapping = {f"gyr_{a}": f"{imu.topic}:angular_velocity.{a}" for a in "xyz"}
    mapping |= {f"acc_{a}": f"{imu.topic}:linear_acceleration.{a}" for a in "xyz"}
    mapping["imu_topic"] = imu.topic
    mapping["rostopic"] = imu.topic  # what Kalibr's imu.yaml names
    mapping["frame_id"] = imu.frame_id
    units = {"t": "ns", "acc": "m/s^2", "gyr": "rad/s"}
    mag_ut = None
    updates: dict[str, np.ndarray] = {}
    if mag is not None:
        held, before = hold(mag.stamp_ns, mag.values["mag"], imu.stamp_ns)
        updates["mag"] = update_indices(mag.stamp_ns, imu.stamp_ns)
        mag_ut = held * 1e6
        warnings += list(mag.warnings)
        warnings.append(
            f"magnetometer {mag.topic} ({mag.stamp_ns.size} messages) held at the IMU stamps "
            "(sample and hold), tesla converted to uT"
        )
        if before:
            warnings.append(f"{before} IMU samples before the first magnetometer message hold it")
        mapping |= {f"mag_{a}": f"{mag.topic}:magnetic_field.{a}" for a in "xyz"}
        mapping["mag_topic"] = mag.topic
        units["mag"] = "T"
    q_ref = _reference(imu)
    if q_ref is not None:
        mapping |= {k: f"{imu.topic}:orientation.{k[1]}" for k in ("qw", "qx", "qy", "qz")}
    return ImuLog(
        t=t,
        acc=imu.values["acc"],
        gyr=imu.values["gyr"],
        mag=mag_ut,
        q_ref=q_ref,
        rate=float(1.0 / np.median(np.diff(t))),
        units=units,
        mapping=mapping,
        warnings=tuple(warnings),
        source=name,
        updates=updates,
        meta={"frame": "enu"},  # REP-103: ENU earth, FLU body
    )


# -- the format's entry points ----------------------------------------------------------------


def read_streams(
    path: Path, options: LoadOptions = DEFAULTS, progress: Progress | None = None
) -> BagStreams:
    """Read the chosen IMU (and magnetometer) topics of a bag; see :class:`BagStreams`.

    Parameters
    ----------
    path:
        A ROS 1 ``.bag``, a ROS 2 bag folder (or its ``metadata.yaml``, or a zip of it), a
        ``.db3`` or an ``.mcap`` file.
    options:
        ``topics`` overrides the default choice; ``max_rows`` caps the IMU messages (413 beyond).
    progress:
        Called as ``progress(messages_done, messages_total)`` after each batch.

    Raises
    ------
    InputError
        Unreadable, truncated or unindexed bag, no IMU topic, an unknown topic (the message lists
        the bag's topics), undecodable messages, too few messages.
    """
    path = Path(path)
    name = options.filename or path.name
    kind = bag_kind(path) or "ros2"
    with _readable(name), bag_path(path) as opened, open_bag(opened, name) as reader:
        topics = _topics(reader)
        frame_of = _frame_lookup(reader, topics)
        imu_topic, mag_topic, notes = choose_topics(topics, options.topics, name, frame_of)
        total = _count(topics[imu_topic]) + (_count(topics[mag_topic]) if mag_topic else 0)
        if options.max_rows is not None and _count(topics[imu_topic]) > options.max_rows:
            raise TooManySamples(
                f"{name}: topic {imu_topic} has {_count(topics[imu_topic])} messages, more than "
                f"the limit of {options.max_rows}"
            )
        imu = read_topic(reader, topics[imu_topic], progress, 0, total)
        mag = None
        if mag_topic is not None:
            mag = read_topic(reader, topics[mag_topic], progress, imu.stamp_ns.size, total)
    log = build_log(imu, mag, name)
    log = _with_notes(log, notes)
    return BagStreams(kind, imu, mag, log)


def _with_notes(log: ImuLog, notes: list[str]) -> ImuLog:
    if not notes:
        return log
    return replace(log, warnings=(*notes, *log.warnings))


def read(path: Path, options: LoadOptions) -> ImuLog:
    """The registry's ``read``: :func:`read_streams` (its ``log``)."""
    return read_streams(path, options).log


def streams(path: Path, options: LoadOptions = DEFAULTS) -> list[StreamInfo]:
    """Every IMU-like topic (Imu, MagneticField) with its count, rate and whether it is chosen.

    The rate is (count - 1) over the span of the bag's receive times (only these topics' records
    are read, none is deserialized).
    """
    path = Path(path)
    name = options.filename or path.name
    with _readable(name), bag_path(path) as opened, open_bag(opened, name) as reader:
        topics = _topics(reader)
        imu_like = {t: c for t, c in topics.items() if _kind_of(c[0].msgtype) != "other"}
        if not imu_like:
            raise InputError(f"{name}: no {IMU_TYPE} topic in the bag; topics: {_listing(topics)}")
        chosen: set[str] = set()
        try:
            imu, mag, _ = choose_topics(topics, options.topics, name, _frame_lookup(reader, topics))
            chosen = {imu, mag} - {None}  # type: ignore[assignment]
        except InputError:
            if options.topics:
                raise
        spans = _receive_spans(reader, [c for conns in imu_like.values() for c in conns])
    out = []
    for topic, conns in sorted(imu_like.items()):
        first, last, count = spans.get(topic, (0, 0, 0))
        rate = (count - 1) / ((last - first) * 1e-9) if count > 1 and last > first else np.nan
        out.append(
            StreamInfo(
                topic,
                _kind_of(conns[0].msgtype),
                conns[0].msgtype,
                count,
                float(rate),
                topic in chosen,
            )
        )
    return out


def _receive_spans(reader: AnyReader, conns: list[Connection]) -> dict[str, tuple[int, int, int]]:
    """topic -> (first, last receive time in ns, count), from the records of ``conns`` only
    (ROS 1: from the bag index, without reading the records)."""
    spans: dict[str, list[int]] = {}
    subs: Sequence[Any] = getattr(reader, "readers", ())
    if not reader.is2 and len(subs) == 1 and hasattr(subs[0], "indexes"):
        for conn in conns:
            entries = subs[0].indexes[conn.id]
            if entries:
                span = spans.setdefault(conn.topic, [entries[0].time, entries[-1].time, 0])
                span[0] = min(span[0], entries[0].time)
                span[1] = max(span[1], entries[-1].time)
                span[2] += len(entries)
        return {t: (a, b, c) for t, (a, b, c) in spans.items()}
    try:
        for conn, timestamp, _ in reader.messages(connections=conns):
            span = spans.setdefault(conn.topic, [timestamp, timestamp, 0])
            span[0] = min(span[0], timestamp)
            span[1] = max(span[1], timestamp)
            span[2] += 1
    except _ERRORS as exc:
        raise InputError(
            f"the bag ends or breaks while listing its topics ({_said(exc)})"
        ) from None
    return {t: (a, b, c) for t, (a, b, c) in spans.items()}


ROSBAG1 = register(LogFormat("rosbag1", "ROS 1 bag", (".bag",), _sniff_ros1, read, streams))
ROS2 = register(
    LogFormat("ros2", "ROS 2 bag (sqlite3)", (".db3", ".zip"), _sniff_ros2, read, streams)
)
MCAP = register(LogFormat("mcap", "MCAP (ROS 2)", (".mcap",), _sniff_mcap, read, streams))
