"""Sensor Logger (the iOS / Android app) exports: one CSV per sensor, zipped, on one time base.

Conventions, as the app documents them (awesome-sensor-logger UNITS.md and COORDINATES.md):
every file is ``time,seconds_elapsed,z,y,x`` (``time`` in ns since the epoch); gyroscope in
rad/s, magnetometer in uT, ``Accelerometer.csv`` the *user* acceleration (gravity removed) and
``Gravity.csv`` gravity, both in m/s^2; ``TotalAcceleration.csv`` (Android) the raw specific
force. On iOS every acceleration has the opposite sign (gravity points -z with the phone flat,
+z on Android) and ``AccelerometerUncalibrated.csv`` is in g, unless "Standardise Units &
Frames" was on (``Metadata.csv``). ``Orientation.csv`` (``qz,qy,qx,qw``) is the phone's own
attitude estimate, x-north z-up on iOS.

The specific force is, in order of preference: the uncalibrated accelerometer (the raw sensor:
what a noise analysis wants), TotalAcceleration, or Accelerometer + Gravity; the gyroscope and
magnetometer prefer their uncalibrated streams too. Everything is put in the Android convention
(specific force up at rest), interpolated onto the gyroscope's timestamps.
"""

from __future__ import annotations

import io
import zipfile
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from imulab.core.frames import Q_ENU_FROM_NWU
from imulab.core.log import ImuLog
from imulab.core.quaternion import qmul
from imulab.core.units import GRAVITY
from imulab.errors import InputError, TooManySamples
from imulab.io.formats import LoadOptions, LogFormat, register
from imulab.io.normalize import MIN_SAMPLES
from imulab.io.stream import Budget

#: Files per role, best first (lower-case base names).
ACC_FILES = ("accelerometeruncalibrated.csv", "totalacceleration.csv", "accelerometer.csv")
GYR_FILES = ("gyroscopeuncalibrated.csv", "gyroscope.csv")
MAG_FILES = ("magnetometeruncalibrated.csv", "uncalibratedmagnetometer.csv", "magnetometer.csv")
_ALL = (*ACC_FILES, *GYR_FILES, *MAG_FILES, "gravity.csv", "orientation.csv")

Members = dict[str, zipfile.ZipInfo]


def claims(archive: zipfile.ZipFile, members: Members) -> bool:
    """True when the zip holds Sensor Logger files (``time,seconds_elapsed,...`` headers)."""
    for key in _ALL:
        if key in members:
            with archive.open(members[key]) as fh:
                head = fh.read(200).lstrip(b"\xef\xbb\xbf").lower()
            return head.startswith(b"time,seconds_elapsed")
    return False


def _read(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, limit: Budget
) -> dict[str, np.ndarray]:
    """The numeric columns of one member (``time`` as int64 ns), by lower-case name."""
    # lazy: archive imports the format registry
    from imulab.io.archive import _read_member

    data = _read_member(archive, info, name, limit)
    try:
        table = pacsv.read_csv(
            io.BytesIO(data),
            convert_options=pacsv.ConvertOptions(column_types={"time": pa.int64()}),
        )
    except (pa.ArrowInvalid, KeyError) as exc:
        raise InputError(
            f"{name}/{info.filename}: cannot be read ({str(exc).splitlines()[0]})"
        ) from None
    out = {}
    for col in table.column_names:
        if pa.types.is_integer(table[col].type) or pa.types.is_floating(table[col].type):
            out[col.strip().lower()] = table[col].to_numpy(zero_copy_only=False)
    if "time" not in out or out["time"].size < MIN_SAMPLES:
        raise InputError(f"{name}/{info.filename}: no time column or fewer than {MIN_SAMPLES} rows")
    return out


def _xyz(cols: dict[str, np.ndarray], file: str) -> np.ndarray:
    try:
        return np.column_stack([np.asarray(cols[a], dtype=np.float64) for a in "xyz"])
    except KeyError:
        raise InputError(f"{file}: no x, y, z columns") from None


def _metadata(archive: zipfile.ZipFile, members: Members) -> dict[str, str]:
    info = members.get("metadata.csv")
    if info is None:
        return {}
    with archive.open(info) as fh:
        text = fh.read(65536).decode("utf-8", "replace").lstrip("\ufeff")
    lines = [ln for ln in text.splitlines() if ln.strip()]
    if len(lines) < 2:
        return {}
    import csv

    keys, values = next(csv.reader([lines[0]])), next(csv.reader([lines[1]]))
    return {k.strip().lower(): v.strip() for k, v in zip(keys, values, strict=False)}


def _interp(t_base: np.ndarray, t: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.column_stack([np.interp(t_base, t, v[:, i]) for i in range(v.shape[1])])


def read_zip(
    archive: zipfile.ZipFile, members: Members, name: str, max_rows: int | None, limit: Budget
) -> ImuLog:
    """Merge a Sensor Logger export into one log (see the module docstring)."""
    meta = _metadata(archive, members)
    platform = meta.get("platform", "").lower()
    standard = meta.get("standardisation", meta.get("standardization", "")).lower() == "true"
    warnings: list[str] = []
    streams: dict[str, tuple[np.ndarray, np.ndarray, str]] = {}  # group -> (t ns, (n,3), file)

    def first(keys: tuple[str, ...]) -> str | None:
        return next((k for k in keys if k in members), None)

    for group, keys in (("gyr", GYR_FILES), ("mag", MAG_FILES)):
        key = first(keys)
        if key is not None:
            cols = _read(archive, members[key], name, limit)
            streams[group] = (cols["time"], _xyz(cols, key), members[key].filename)
    acc = _specific_force(archive, members, name, limit, platform, standard, warnings)
    if acc is not None:
        streams["acc"] = acc
    if not streams:
        raise InputError(f"{name}: a Sensor Logger export without gyroscope or accelerometer files")
    base = "gyr" if "gyr" in streams else "acc"
    t_ns = streams[base][0]
    lo = max(int(s[0][0]) for s in streams.values())
    hi = min(int(s[0][-1]) for s in streams.values())
    keep = (t_ns >= lo) & (t_ns <= hi)
    if int(keep.sum()) < MIN_SAMPLES:
        raise InputError(f"{name}: the sensor files overlap in {int(keep.sum())} samples")
    if max_rows is not None and int(keep.sum()) > max_rows:
        raise TooManySamples.rows(name, max_rows)
    t0 = int(t_ns[keep][0])
    t = (t_ns[keep] - t0).astype(np.float64) * 1e-9
    sensors: dict[str, np.ndarray | None] = {"acc": None, "gyr": None, "mag": None}
    mapping: dict[str, str] = {"t": f"{PurePosixPath(streams[base][2]).name}:time"}
    for group, (ts, values, file) in streams.items():
        rel = (ts - t0).astype(np.float64) * 1e-9
        sensors[group] = values[keep] if group == base else _interp(t, rel, values)
        for axis in "xyz":
            mapping[f"{group}_{axis}"] = f"{PurePosixPath(file).name}:{axis}"
    others = [PurePosixPath(f).name for g, (_, _, f) in streams.items() if g != base]
    if others:
        warnings.append(
            f"{', '.join(others)} interpolated (linear) onto the "
            f"{PurePosixPath(streams[base][2]).name} timestamps over the {t[-1]:.3f} s all cover"
        )
    q_ref = _orientation(archive, members, name, limit, t, t0, platform, standard, warnings)
    out_meta: dict[str, Any] = {"format": "sensor-logger", "frame": "enu"}
    if meta.get("device name") or meta.get("device"):
        out_meta["device"] = meta.get("device name") or meta.get("device")
    if platform:
        out_meta["platform"] = platform
    if q_ref is not None:
        out_meta["reference"] = "the phone's own orientation estimate (Orientation.csv)"
    return ImuLog(
        t=np.ascontiguousarray(t),
        acc=None if sensors["acc"] is None else np.ascontiguousarray(sensors["acc"]),
        gyr=None if sensors["gyr"] is None else np.ascontiguousarray(sensors["gyr"]),
        mag=None if sensors["mag"] is None else np.ascontiguousarray(sensors["mag"]),
        q_ref=q_ref,
        rate=1.0 / float(np.median(np.diff(t))),
        units={"t": "ns", "acc": "m/s^2", "gyr": "rad/s", "mag": "uT"},
        mapping=mapping,
        warnings=tuple(warnings),
        source=name,
        meta=out_meta,
    )


def _specific_force(
    archive: zipfile.ZipFile,
    members: Members,
    name: str,
    limit: Budget,
    platform: str,
    standard: bool,
    warnings: list[str],
) -> tuple[np.ndarray, np.ndarray, str] | None:
    """(t ns, specific force (n, 3) m/s^2 up at rest, file) from the best acceleration files."""
    ios = platform == "ios" and not standard
    if "accelerometeruncalibrated.csv" in members:
        info = members["accelerometeruncalibrated.csv"]
        cols = _read(archive, info, name, limit)
        v = _xyz(cols, info.filename)
        if not platform:  # iOS writes g: a norm near 1 tells it
            ios = abs(float(np.median(np.linalg.norm(v, axis=1))) - 1.0) < 0.3
            warnings.append(
                f"no platform in Metadata.csv: {info.filename} read as "
                f"{'iOS (g, inertial-force sign)' if ios else 'Android (m/s^2)'} from its norm"
            )
        if ios:
            v = -GRAVITY * v
            warnings.append(
                f"{info.filename}: iOS g with inertial-force sign -> m/s^2, sign flipped"
            )
        return cols["time"], v, info.filename
    if "totalacceleration.csv" in members:
        info = members["totalacceleration.csv"]
        cols = _read(archive, info, name, limit)
        return cols["time"], _xyz(cols, info.filename), info.filename
    if "accelerometer.csv" in members and "gravity.csv" in members:
        ua = _read(archive, members["accelerometer.csv"], name, limit)
        gr = _read(archive, members["gravity.csv"], name, limit)
        user, grav = _xyz(ua, "Accelerometer.csv"), _xyz(gr, "Gravity.csv")
        rel = (gr["time"] - ua["time"][0]).astype(np.float64)
        grav_on_user = _interp((ua["time"] - ua["time"][0]).astype(np.float64), rel, grav)
        v = user + grav_on_user
        if ios:
            v = -v
        sign = " with the sign flipped (iOS)" if ios else ""
        warnings.append(
            "specific force = Accelerometer.csv (user acceleration) + Gravity.csv" + sign
        )
        return ua["time"], v, members["accelerometer.csv"].filename
    if "accelerometer.csv" in members:
        warnings.append(
            "Accelerometer.csv is acceleration without gravity and there is no Gravity.csv: "
            "the log has no accelerometer"
        )
    return None


def _orientation(
    archive: zipfile.ZipFile,
    members: Members,
    name: str,
    limit: Budget,
    t: np.ndarray,
    t0: int,
    platform: str,
    standard: bool,
    warnings: list[str],
) -> np.ndarray | None:
    info = members.get("orientation.csv")
    if info is None:
        return None
    try:
        cols = _read(archive, info, name, limit)
    except InputError as exc:
        warnings.append(f"Orientation.csv not used as a reference: {exc}")
        return None
    try:
        q = np.column_stack(
            [np.asarray(cols[k], dtype=np.float64) for k in ("qw", "qx", "qy", "qz")]
        )
    except KeyError:
        return None
    q = (
        q
        * np.where(np.cumsum(np.r_[0, np.sum(q[1:] * q[:-1], axis=1) < 0]) % 2, -1.0, 1.0)[:, None]
    )
    rel = (cols["time"] - t0).astype(np.float64) * 1e-9
    qi = _interp(t, rel, q)
    qi /= np.linalg.norm(qi, axis=1, keepdims=True)
    if platform == "ios" and not standard:
        qi = qmul(Q_ENU_FROM_NWU, qi)
    warnings.append(
        "Orientation.csv taken as the reference: it is the phone's own estimate, not a ground "
        "truth (errors against it compare two estimators)"
    )
    return np.ascontiguousarray(qi)


def _sniff(head: bytes, name: str) -> bool:
    return False  # claimed inside zips (see claims)


def _read_path(path: Path, options: LoadOptions) -> ImuLog:
    """A Sensor Logger zip from its path (the loader's zip reader, then its last steps)."""
    # lazy: archive and the loader import the format registry
    from imulab.io.archive import load_zip
    from imulab.io.loader import _read_bytes, text_limit
    from imulab.io.normalize import finish

    raw, name = _read_bytes(path, options.filename)
    limit = text_limit(options.max_rows)
    return finish(load_zip(raw, name, options.mapping, options.max_rows, limit), options.mapping)


SENSOR_LOGGER = register(
    LogFormat(
        name="sensor-logger",
        label="Sensor Logger export (iOS / Android, zipped per-sensor CSVs)",
        suffixes=(),  # claimed inside zips only
        sniff=_sniff,
        read=_read_path,
        extra={"claims_zip": claims, "read_zip": read_zip, "text": True},
    )
)
