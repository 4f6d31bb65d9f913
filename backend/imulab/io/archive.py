"""Zip archives: a zipped log, or Sensor Logger's one-file-per-sensor export on one time base.

Sensor Logger (the Android/iOS app; its units and axes are documented in the app's public
"awesome-sensor-logger" UNITS.md and COORDINATES.md) writes ``Gyroscope.csv``,
``Magnetometer.csv``, ``TotalAcceleration.csv`` and more, each ``time,seconds_elapsed,z,y,x`` with
``time`` in ns since the epoch; gyroscope in rad/s, magnetometer in uT, acceleration in m/s^2 on
the device axes. ``Accelerometer.csv`` is acceleration *without* gravity (and of opposite sign on
iOS), so it is not a specific force and is not used; ``TotalAcceleration.csv`` (Android) is.
``Orientation.csv`` is the phone's own estimate in a platform-dependent frame: not used as a
reference. The sensors are merged onto the gyroscope's timestamps (else the accelerometer's) over
the interval they all cover, by linear interpolation.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Mapping
from pathlib import PurePosixPath
from typing import Any

import numpy as np

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.loader import (
    DECOMPRESS_STEP,
    MIN_SAMPLES,
    Budget,
    _decompress,
    _LineGuard,
    load_text,
)

#: Sensor Logger file per channel group, in the order that picks the time base.
SENSOR_LOGGER_FILES = (
    ("gyr", "gyroscope.csv"),
    ("acc", "totalacceleration.csv"),
    ("mag", "magnetometer.csv"),
)
_LOG_SUFFIXES = (".csv", ".csv.gz", ".txt", ".tsv")
#: Most members a zip may list (a Sensor Logger export has about 15).
MAX_MEMBERS = 1000
#: File names listed in a message at most.
_LISTED = 10


def load_zip(
    data: bytes,
    name: str,
    mapping: Mapping[str, Any] | None,
    max_rows: int | None,
    limit: int | Budget,
) -> ImuLog:
    """Read a zip holding one log, or a Sensor Logger export (see the module docstring).

    Parameters
    ----------
    data:
        The archive's bytes.
    name:
        Its name, for messages.
    mapping, max_rows:
        As for :func:`imulab.io.loader.load` (a mapping applies to a single zipped log only).
    limit:
        Largest decompressed size of all members together in bytes, or the budget left by the
        outer layers (InputError 413 beyond it).
    """
    budget = limit if isinstance(limit, Budget) else Budget(limit)
    try:
        archive = zipfile.ZipFile(io.BytesIO(data))
    except zipfile.BadZipFile:
        raise InputError(f"{name}: not a valid zip archive") from None
    infos = archive.infolist()
    if len(infos) > MAX_MEMBERS:
        raise InputError(
            f"{name}: the zip lists {len(infos)} members, more than {MAX_MEMBERS}; "
            "a zip must hold one log or a Sensor Logger export"
        )
    members = {}
    for info in infos:
        path = PurePosixPath(info.filename)
        if info.is_dir() or "__MACOSX" in path.parts or path.name.startswith("."):
            continue
        if path.name.lower().endswith(_LOG_SUFFIXES):
            members[path.name.lower()] = info
    if any(key in members for _, key in SENSOR_LOGGER_FILES):
        if mapping:
            raise InputError(f"{name}: a mapping cannot be applied to a Sensor Logger archive")
        return _sensor_logger(archive, members, name, max_rows, budget)
    if len(members) != 1:
        names = sorted(i.filename[:80] for i in members.values())
        found = ", ".join(names[:_LISTED]) or "none"
        if len(names) > _LISTED:
            found += f", ... ({len(names)} files)"
        raise InputError(
            f"{name}: a zip must hold one log or a Sensor Logger export; CSV files found: {found}"
        )
    (info,) = members.values()
    text = _read_member(archive, info, name, budget)
    return load_text(text, f"{name}/{PurePosixPath(info.filename).name}", mapping, max_rows)[0]


def _read_member(
    archive: zipfile.ZipFile, info: zipfile.ZipInfo, name: str, budget: Budget
) -> bytes:
    """One member's text, read in steps charged to ``budget`` (a gzip member is unpacked on
    the same budget), with the line-length limit checked while it is read."""
    member = f"{name}/{info.filename[:120]}"
    if info.file_size > budget.left:
        raise InputError(
            f"{member}: decompresses to more than {budget.limit} bytes (the limit, over the "
            f"file's every layer): {info.file_size} bytes",
            status_code=413,
        )
    parts: list[bytes] = []
    guard = _LineGuard(member)
    gzipped = False
    try:
        with archive.open(info) as fh:
            while chunk := fh.read(DECOMPRESS_STEP):
                budget.charge(len(chunk), member)
                gzipped = gzipped or (not parts and chunk[:2] == b"\x1f\x8b")
                if not gzipped:
                    guard.feed(chunk)
                parts.append(chunk)
    except (zipfile.BadZipFile, EOFError, OSError, NotImplementedError) as exc:
        raise InputError(f"{member}: cannot be extracted ({exc})") from None
    raw = b"".join(parts)
    if not gzipped:
        return raw
    budget.charge(-len(raw), member)  # the compressed bytes are not text: charge the output
    return _decompress(raw, member, budget)


def _sensor_logger(
    archive: zipfile.ZipFile,
    members: dict[str, zipfile.ZipInfo],
    name: str,
    max_rows: int | None,
    limit: Budget,
) -> ImuLog:
    warnings: list[str] = []
    if "accelerometer.csv" in members and "totalacceleration.csv" not in members:
        warnings.append(
            "Accelerometer.csv is acceleration without gravity (Sensor Logger), not a specific "
            "force: not used, so the log has no accelerometer"
        )
    if "orientation.csv" in members:
        warnings.append(
            "Orientation.csv (the phone's own estimate, in a platform-dependent frame) is not "
            "used as a reference"
        )
    parts: dict[str, tuple[ImuLog, float, str]] = {}
    for group, key in SENSOR_LOGGER_FILES:
        if key not in members:
            continue
        info = members[key]
        file = PurePosixPath(info.filename).name
        log, t0 = load_text(_read_member(archive, info, name, limit), file, None, max_rows)
        if log.sensor(group) is None or not np.isfinite(t0):
            raise InputError(f"{name}/{file}: no {group} x, y, z and time columns found")
        parts[group] = (log, t0, file)
        warnings.extend(f"{file}: {w}" for w in log.warnings)
    base_group = next(iter(parts))
    base, base_t0, base_file = parts[base_group]
    # Times relative to the base file's first sample, in s.
    starts = {g: t0 - base_t0 for g, (_, t0, _) in parts.items()}
    lo = max(starts[g] for g in parts)
    hi = min(starts[g] + parts[g][0].duration for g in parts)
    keep = (base.t >= lo) & (base.t <= hi)
    if int(keep.sum()) < MIN_SAMPLES:
        raise InputError(
            f"{name}: the sensor files overlap in {max(hi - lo, 0.0):.3g} s, "
            f"{int(keep.sum())} samples; at least {MIN_SAMPLES} are needed"
        )
    t_base = base.t[keep]
    sensors: dict[str, np.ndarray | None] = {"acc": None, "gyr": None, "mag": None}
    units = {"t": base.units.get("t", "s")}
    mapping: dict[str, str] = {"t": f"{base_file}:{base.mapping.get('t', 't')}"}
    for group, (log, _, file) in parts.items():
        values = log.sensor(group)
        if values is None:  # pragma: no cover - checked above
            continue
        if group == base_group:
            sensors[group] = np.ascontiguousarray(values[keep])
        else:
            t_other = log.t + starts[group]
            sensors[group] = np.column_stack(
                [np.interp(t_base, t_other, values[:, i]) for i in range(3)]
            )
        units[group] = log.units[group]
        for axis in "xyz":
            key = f"{group}_{axis}"
            mapping[key] = f"{file}:{log.mapping.get(key, axis)}"
    others = [f for g, (_, _, f) in parts.items() if g != base_group]
    if others:
        warnings.append(
            f"{', '.join(others)} interpolated (linear) onto the {base_file} timestamps over the "
            f"{t_base[-1] - t_base[0]:.3f} s all files cover"
        )
    t = t_base - t_base[0]
    return ImuLog(
        t=np.ascontiguousarray(t),
        acc=sensors["acc"],
        gyr=sensors["gyr"],
        mag=sensors["mag"],
        q_ref=None,
        rate=1.0 / float(np.median(np.diff(t))),
        units=units,
        mapping=mapping,
        warnings=tuple(warnings),
        source=name,
    )
