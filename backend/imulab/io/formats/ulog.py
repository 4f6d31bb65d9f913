"""PX4 flight logs (ULog ``.ulg``), read with ``pyulog``.

Streams (named ``message[instance]``):

- IMU: ``sensor_combined`` (``gyro_rad[0..2]`` rad/s, ``accelerometer_m_s2[0..2]`` m/s^2,
  ``timestamp`` in us: the gyro sample time, which is the log's time base);
- magnetometer: ``vehicle_magnetometer`` (``magnetometer_ga[0..2]``, gauss), else ``sensor_mag``
  (``x, y, z``, gauss), else the ``magnetometer_ga`` fields older PX4 versions put in
  ``sensor_combined`` itself (stream ``sensor_combined[0].magnetometer_ga``, updated at
  ``timestamp + magnetometer_timestamp_relative``); gauss converted to uT (x 100);
- reference: ``vehicle_attitude`` (``q[0..3]``, w first, rotating FRD body vectors into NED).

PX4's FRD body and NED earth frames are converted to imulab's FLU and ENU with
:mod:`imulab.core.frames` (vectors: y and z negated; attitudes: ``q_e * q * conj(q_b)``).

Default: the ``sensor_combined`` instance with the most messages, the first magnetometer source
above with the most messages (PX4 logs carry no device id on ``sensor_combined`` to match), and
``vehicle_attitude``. ``LoadOptions.topics`` names streams to read instead.

Multi-rate: the magnetometer and the attitude keep their own time bases in
:class:`ULogStreams`; on the :class:`ImuLog` the magnetometer is held at the IMU stamps (nearest
previous value, sample and hold) and the reference attitude is interpolated (normalized linear
interpolation, NaN outside its span), see :mod:`imulab.io.formats.align`.

A file cut inside a message is refused with the byte offset (the walk over the message headers
in :func:`check_complete` finds it; pyulog alone would silently stop there).
"""

from __future__ import annotations

import contextlib
import io
import mmap
import struct
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from pyulog import ULog
from pyulog.exceptions import ULogException

from imulab.core.frames import frd_ned_to_flu_enu, frd_to_flu
from imulab.core.log import ImuLog
from imulab.core.rows import rows_finite
from imulab.errors import InputError, TooManySamples
from imulab.io.formats import LoadOptions, LogFormat, StreamInfo, register
from imulab.io.formats.align import hold, increasing, interpolate_quaternions, update_indices

MAGIC = b"ULog\x01\x12\x35"
#: The messages read (every other message of the log is skipped by pyulog's filter).
MESSAGES = ("sensor_combined", "vehicle_magnetometer", "sensor_mag", "vehicle_attitude")
#: Fewest IMU samples a log may have (the loader's MIN_SAMPLES).
MIN_MESSAGES = 10
#: The options when none are given (choose topics by default, no row limit).
DEFAULTS = LoadOptions()
#: uT per gauss.
UT_PER_GAUSS = 100.0
#: ``magnetometer_timestamp_relative`` value meaning "no magnetometer data".
_RELATIVE_INVALID = 2147483647
_HEADER_BYTES = 16
_KIND = {
    "sensor_combined": "imu",
    "vehicle_magnetometer": "mag",
    "sensor_mag": "mag",
    "vehicle_attitude": "attitude",
}
_MAG_FIELDS = {"vehicle_magnetometer": "magnetometer_ga[{}]", "sensor_mag": "xyz"}
_EMBEDDED_MAG = "sensor_combined[0].magnetometer_ga"


@dataclass(frozen=True)
class Stream:
    """One stream on its own time base.

    Attributes:
        name: ``message[instance]``.
        t_us: (m,) int64 sample times in us (PX4 boot time), strictly increasing.
        values: (m, 3) FLU vectors in SI units (uT for the magnetometer) or (m, 4) wxyz
            attitudes FLU -> ENU.
    """

    name: str
    t_us: np.ndarray
    values: np.ndarray


@dataclass(frozen=True)
class ULogStreams:
    """The chosen streams on their own time bases, and the one-time-base :class:`ImuLog`."""

    imu_name: str
    imu_t_us: np.ndarray
    mag: Stream | None
    attitude: Stream | None
    log: ImuLog


def _sniff(head: bytes, name: str) -> bool:
    return head.startswith(MAGIC)


def check_complete(path: Path, name: str) -> None:
    """Walk the message headers (u16 size, u8 type, payload); InputError if one is cut off."""
    with path.open("rb") as f:
        size = path.stat().st_size
        if size < _HEADER_BYTES:
            raise InputError(f"{name}: {size} bytes is too short for a ULog header")
        with mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ) as data:
            if data[: len(MAGIC)] != MAGIC:
                raise InputError(f"{name}: not a ULog file (the magic bytes are missing)")
            offset = _HEADER_BYTES
            unpack = struct.Struct("<HB").unpack_from
            while offset + 3 <= size:
                msg_size, _ = unpack(data, offset)
                if offset + 3 + msg_size > size:
                    break
                offset += 3 + msg_size
    if offset != size:
        raise InputError(
            f"{name}: the log is cut mid-message at byte {offset} of {size} (a truncated "
            "download or a logger that lost power)"
        )


def _open(path: Path, name: str) -> tuple[ULog, list[str]]:
    """The parsed ULog and what pyulog said of damage in it, as warnings. pyulog prints its
    warnings (an id without a subscription, "File corruption detected") to stdout, where they
    would mix with a command's output (``--json``) and reach no user: they are taken here."""
    check_complete(path, name)
    said = io.StringIO()
    try:
        with contextlib.redirect_stdout(said):
            ulog = ULog(str(path), list(MESSAGES), disable_str_exceptions=True)
    except (ULogException, struct.error, ValueError, IndexError, KeyError, OSError) as exc:
        raise InputError(f"{name}: not a readable ULog ({exc})") from None
    return ulog, _damage_warnings(said.getvalue())


def _damage_warnings(printed: str) -> list[str]:
    """One warning for pyulog's printed complaints about damaged data (none: no warning)."""
    lines = printed.splitlines()
    orphans = sum("no subscription found" in line for line in lines)
    corrupt = sum("corruption" in line.lower() for line in lines)
    if not orphans and not corrupt:
        return []
    parts = [f"{corrupt} damaged stretches skipped"] if corrupt else []
    if orphans:  # (pyulog says it once an id)
        parts.append(f"records of {orphans} unknown stream ids skipped")
    return [
        f"the ULog is damaged ({', '.join(parts)}): the samples read are those the reader could "
        "place; check the log's gaps"
    ]


def _datasets(ulog: ULog) -> dict[str, Any]:
    return {f"{d.name}[{d.multi_id}]": d for d in ulog.data_list}


def _time(data: dict[str, np.ndarray]) -> np.ndarray:
    key = "timestamp_sample" if "timestamp_sample" in data else "timestamp"
    return np.asarray(data[key], dtype=np.int64)


def _triad(data: dict[str, np.ndarray], fmt: str, message: str) -> np.ndarray:
    keys = list("xyz") if fmt == "xyz" else [fmt.format(i) for i in range(3)]
    missing = [k for k in keys if k not in data]
    if missing:
        raise InputError(f"{message}: the log's definition has no field {missing[0]}")
    return np.column_stack([np.asarray(data[k], dtype=np.float64) for k in keys])


def _has_embedded_mag(datasets: dict[str, Any]) -> bool:
    sc = datasets.get("sensor_combined[0]")
    if sc is None or "magnetometer_ga[0]" not in sc.data:
        return False
    rel = sc.data.get("magnetometer_timestamp_relative")
    return rel is not None and bool(np.any(rel != _RELATIVE_INVALID))


def _stream_names(datasets: dict[str, Any]) -> dict[str, str]:
    """stream name -> kind, for the IMU-like streams of the log."""
    out = {n: _KIND[d.name] for n, d in datasets.items() if d.name in _KIND}
    if _has_embedded_mag(datasets):
        out[_EMBEDDED_MAG] = "mag"
    return out


def _normalize(name: str) -> str:
    return name if "[" in name else f"{name}[0]"


def choose_streams(
    datasets: dict[str, Any], wanted: tuple[str, ...], name: str
) -> dict[str, str | None]:
    """kind ("imu", "mag", "attitude") -> the chosen stream name (None when absent)."""
    kinds = _stream_names(datasets)
    chosen: dict[str, str | None] = {"imu": None, "mag": None, "attitude": None}
    for w in wanted:
        stream = w if w == _EMBEDDED_MAG else _normalize(w)
        if stream not in kinds:
            listing = ", ".join(sorted(kinds)) or "none"
            raise InputError(f"{name}: no stream {w!r} in the log; streams: {listing}", 404)
        chosen[kinds[stream]] = stream
    if chosen["imu"] is None:
        imus = [n for n, k in kinds.items() if k == "imu"]
        if not imus:
            present = ", ".join(sorted({d.name for d in datasets.values()})) or "none"
            raise InputError(f"{name}: no sensor_combined message in the log; messages: {present}")
        chosen["imu"] = max(imus, key=lambda n: (len(datasets[n].data["timestamp"]), n))
    if chosen["mag"] is None:
        chosen["mag"] = _default_mag(datasets, kinds)
    if chosen["attitude"] is None and "vehicle_attitude[0]" in kinds:
        chosen["attitude"] = "vehicle_attitude[0]"
    return chosen


def _default_mag(datasets: dict[str, Any], kinds: dict[str, str]) -> str | None:
    for message in ("vehicle_magnetometer", "sensor_mag"):
        found = [n for n in kinds if n.startswith(message + "[")]
        if found:
            return max(found, key=lambda n: (len(datasets[n].data["timestamp"]), n))
    return _EMBEDDED_MAG if _EMBEDDED_MAG in kinds else None


def _imu(datasets: dict[str, Any], stream: str, name: str) -> tuple[np.ndarray, ...]:
    """(t_us, gyr, acc) of a sensor_combined instance, FLU, non-increasing stamps dropped."""
    data = datasets[stream].data
    t = np.asarray(data["timestamp"], dtype=np.int64)
    gyr = frd_to_flu(_triad(data, "gyro_rad[{}]", stream))
    acc = frd_to_flu(_triad(data, "accelerometer_m_s2[{}]", stream))
    keep = increasing(t)
    if t.size < MIN_MESSAGES:
        raise InputError(f"{name}: {stream} has {t.size} samples, need {MIN_MESSAGES}")
    bad = ~(rows_finite(gyr) & rows_finite(acc))
    if np.any(bad & keep):
        row = int(np.flatnonzero(bad & keep)[0])
        raise InputError(f"{name}: {stream} sample {row} holds a non-finite value")
    return t[keep], gyr[keep], acc[keep], np.asarray(t.size - np.count_nonzero(keep))


def _mag(datasets: dict[str, Any], stream: str) -> Stream:
    """The magnetometer stream in uT, FLU, at its own update instants."""
    if stream == _EMBEDDED_MAG:
        data = datasets["sensor_combined[0]"].data
        rel = np.asarray(data["magnetometer_timestamp_relative"], dtype=np.int64)
        valid = rel != _RELATIVE_INVALID
        t = np.asarray(data["timestamp"], dtype=np.int64)[valid] + rel[valid]
        values = _triad(data, "magnetometer_ga[{}]", stream)[valid]
    else:
        data = datasets[stream].data
        t = _time(data)
        values = _triad(data, _MAG_FIELDS[datasets[stream].name], stream)
    keep = increasing(t) & rows_finite(values)
    return Stream(stream, t[keep], frd_to_flu(values[keep]) * UT_PER_GAUSS)


def _attitude(datasets: dict[str, Any], stream: str) -> Stream:
    data = datasets[stream].data
    t = _time(data)
    q = np.column_stack([np.asarray(data[f"q[{i}]"], dtype=np.float64) for i in range(4)])
    norm = np.linalg.norm(q, axis=1)
    keep = increasing(t) & np.isfinite(norm) & (np.abs(norm - 1.0) < 1e-2)
    q = q[keep] / norm[keep, None]
    return Stream(stream, t[keep], frd_ned_to_flu_enu(q))


def read_streams(path: Path, options: LoadOptions = DEFAULTS) -> ULogStreams:
    """Read the chosen streams of a ULog; see the module docstring and :class:`ULogStreams`.

    Raises
    ------
    InputError
        Not a ULog, cut mid-message, no sensor_combined, an unknown stream name (the message
        lists the log's streams), too few samples, more than ``options.max_rows`` samples.
    """
    path = Path(path)
    name = options.filename or path.name
    ulog, damage = _open(path, name)
    datasets = _datasets(ulog)
    chosen = choose_streams(datasets, options.topics, name)
    imu_name = str(chosen["imu"])
    t_us, gyr, acc, n_dropped = _imu(datasets, imu_name, name)
    if options.max_rows is not None and t_us.size > options.max_rows:
        raise TooManySamples(
            f"{name}: {imu_name} has {t_us.size} samples, more than the limit of {options.max_rows}"
        )
    mag = _mag(datasets, chosen["mag"]) if chosen["mag"] else None
    att = _attitude(datasets, chosen["attitude"]) if chosen["attitude"] else None
    log = _build(name, imu_name, t_us, gyr, acc, mag, att, int(n_dropped), damage)
    return ULogStreams(imu_name, t_us, mag, att, log)


def _build(
    name: str,
    imu_name: str,
    t_us: np.ndarray,
    gyr: np.ndarray,
    acc: np.ndarray,
    mag: Stream | None,
    att: Stream | None,
    n_dropped: int,
    damage: list[str],
) -> ImuLog:
    warnings = ["PX4 FRD body / NED earth converted to FLU / ENU", *damage]
    if n_dropped:
        warnings.append(f"{imu_name}: {n_dropped} samples with a non-increasing timestamp dropped")
    units = {"t": "us", "acc": "m/s^2", "gyr": "rad/s"}
    mapping = {f"gyr_{a}": f"{imu_name}.gyro_rad[{i}]" for i, a in enumerate("xyz")}
    mapping |= {f"acc_{a}": f"{imu_name}.accelerometer_m_s2[{i}]" for i, a in enumerate("xyz")}
    mapping["imu_topic"] = imu_name
    mag_ut = None
    updates: dict[str, np.ndarray] = {}
    if mag is not None and mag.t_us.size:
        mag_ut, before = hold(mag.t_us, mag.values, t_us)
        updates["mag"] = update_indices(mag.t_us, t_us)
        units["mag"] = "gauss"
        mapping["mag_topic"] = mag.name
        warnings.append(
            f"magnetometer {mag.name} ({mag.t_us.size} updates) held at the IMU stamps "
            "(sample and hold), gauss converted to uT"
        )
        if before:
            warnings.append(f"{before} IMU samples before the first magnetometer update hold it")
    q_ref = None
    if att is not None and att.t_us.size > 1:
        q_ref = interpolate_quaternions(att.t_us, att.values, t_us)
        mapping["q_ref"] = att.name
        warnings.append(f"reference {att.name} interpolated to the IMU stamps")
    t = (t_us - t_us[0]).astype(np.float64) * 1e-6
    return ImuLog(
        t=t,
        acc=acc,
        gyr=gyr,
        mag=mag_ut,
        q_ref=q_ref,
        rate=float(1.0 / np.median(np.diff(t))),
        units=units,
        mapping=mapping,
        warnings=tuple(warnings),
        source=name,
        updates=updates,
        meta={"frame": "ned"},
    )


def read(path: Path, options: LoadOptions) -> ImuLog:
    """The registry's ``read``: :func:`read_streams` (its ``log``)."""
    return read_streams(path, options).log


def streams(path: Path, options: LoadOptions = DEFAULTS) -> list[StreamInfo]:
    """Every IMU-like stream with its sample count, mean rate and whether it is chosen."""
    path = Path(path)
    name = options.filename or path.name
    datasets = _datasets(_open(path, name)[0])
    kinds = _stream_names(datasets)
    chosen = set(choose_streams(datasets, options.topics, name).values())
    out = []
    for stream, kind in sorted(kinds.items()):
        if stream == _EMBEDDED_MAG:
            t = _mag(datasets, stream).t_us
            msgtype = "sensor_combined.magnetometer_ga"
        else:
            t = _time(datasets[stream].data)
            msgtype = datasets[stream].name
        span = (t[-1] - t[0]) * 1e-6 if t.size > 1 else 0.0
        rate = (t.size - 1) / span if span > 0 else float("nan")
        out.append(StreamInfo(stream, kind, msgtype, int(t.size), float(rate), stream in chosen))
    return out


ULOG = register(LogFormat("ulog", "PX4 ULog", (".ulg",), _sniff, read, streams))
