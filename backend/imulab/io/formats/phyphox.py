"""phyphox exports: one CSV (``"Time (s)","Acceleration x (m/s^2)",...``) or a zip of them.

phyphox names each column after its quantity: ``Acceleration x (m/s^2)`` ("Acceleration with g":
a specific force), ``Linear Acceleration x (m/s^2)`` (gravity removed: not a specific force, so
never used for inclination), ``Gyroscope x (rad/s)``, ``Magnetic field x (µT)``. A zip export
holds one CSV per sensor (all on the experiment's clock, ``Time (s)`` from its start) and a
``meta/`` folder (``device.csv``: property, value rows). The sensors are interpolated onto the
gyroscope's timestamps (else the accelerometer's) over the interval they all cover.
"""

from __future__ import annotations

import csv
import re
import zipfile
from pathlib import Path, PurePosixPath
from typing import Any

import numpy as np

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.formats import LoadOptions, LogFormat, register
from imulab.io.formats.text import read_file, read_text
from imulab.io.normalize import MIN_SAMPLES
from imulab.io.stream import Budget

Members = dict[str, zipfile.ZipInfo]


#: phyphox's column names: a quantity, a lower-case axis, the unit in parentheses.
_PHYPHOX_COLUMN = re.compile(
    rb"(Acceleration|Linear Acceleration|Gyroscope|Magnetic field) [xyz] \("
)


def _is_phyphox_head(head: bytes) -> bool:
    """phyphox's header: ``"Time (s)"`` first, then e.g. ``"Acceleration x (m/s^2)"`` (x-io's
    ``Time (s),Gyroscope X (deg/s)`` has upper-case axes and is not phyphox)."""
    first = head.lstrip(b"\xef\xbb\xbf").split(b"\n", 1)[0]
    return (
        b"\0" not in first
        and first.lstrip(b'"').startswith(b"Time (s)")
        and bool(_PHYPHOX_COLUMN.search(first))
    )


def _sniff(head: bytes, name: str) -> bool:
    return not name.lower().endswith(".zip") and _is_phyphox_head(head)


def _read_bytes(data: bytes, name: str, options: LoadOptions) -> tuple[ImuLog, float]:
    log, t0 = read_text(data, name, options.mapping, options.max_rows)
    return _tag(log), t0


def _tag(log: ImuLog) -> ImuLog:
    from dataclasses import replace

    return replace(log, meta={**log.meta, "format": "phyphox"})


def claims(archive: zipfile.ZipFile, members: Members) -> bool:
    """True for a phyphox zip: a ``meta/`` folder, or CSVs whose header starts ``Time (s)``."""
    if any(PurePosixPath(i.filename).parts[:1] == ("meta",) for i in archive.infolist()):
        return True
    heads = []
    for info in members.values():
        with archive.open(info) as fh:
            heads.append(_is_phyphox_head(fh.read(512)))
    return bool(heads) and all(heads) and len(heads) > 1


def _device(archive: zipfile.ZipFile) -> str | None:
    for info in archive.infolist():
        if info.filename.lower().endswith("meta/device.csv"):
            with archive.open(info) as fh:
                rows = list(csv.reader(fh.read(65536).decode("utf-8", "replace").splitlines()))
            props = {r[0].strip().lower(): r[1].strip() for r in rows if len(r) >= 2}
            model = " ".join(p for p in (props.get("devicebrand"), props.get("devicemodel")) if p)
            return model or None
    return None


def read_zip(
    archive: zipfile.ZipFile, members: Members, name: str, max_rows: int | None, limit: Budget
) -> ImuLog:
    """Merge a phyphox zip's per-sensor CSVs into one log."""
    # lazy: archive imports the format registry
    from imulab.io.archive import _read_member

    parts: dict[str, tuple[ImuLog, float, str]] = {}
    warnings: list[str] = []
    for info in sorted(members.values(), key=lambda i: i.filename):
        if PurePosixPath(info.filename).parts[:1] == ("meta",):
            continue
        file = PurePosixPath(info.filename).name
        try:
            log, t0 = read_text(_read_member(archive, info, name, limit), file, None, max_rows)
        except InputError as exc:
            warnings.append(f"{file} skipped: {exc}")
            continue
        warnings.extend(f"{file}: {w}" for w in log.warnings)
        for group in log.sensors():
            if group not in parts:
                parts[group] = (log, t0, file)
    if not parts:
        raise InputError(f"{name}: no accelerometer, gyroscope or magnetometer file in this export")
    base_group = "gyr" if "gyr" in parts else next(iter(parts))
    base, base_t0, base_file = parts[base_group]
    starts = {g: t0 - base_t0 for g, (_, t0, _) in parts.items()}
    lo = max(starts.values())
    hi = min(starts[g] + parts[g][0].duration for g in parts)
    keep = (base.t >= lo) & (base.t <= hi)
    if int(keep.sum()) < MIN_SAMPLES:
        raise InputError(f"{name}: the sensor files overlap in {int(keep.sum())} samples")
    t = base.t[keep]
    sensors: dict[str, np.ndarray | None] = {"acc": None, "gyr": None, "mag": None}
    units = {"t": base.units.get("t", "s")}
    mapping = {"t": f"{base_file}:{base.mapping.get('t', 't')}"}
    for group, (log, _, file) in parts.items():
        values = log.sensor(group)
        assert values is not None
        if log is base:
            sensors[group] = np.ascontiguousarray(values[keep])
        else:
            tt = log.t + starts[group]
            sensors[group] = np.column_stack([np.interp(t, tt, values[:, i]) for i in range(3)])
        units[group] = log.units[group]
        for axis in "xyz":
            mapping[f"{group}_{axis}"] = f"{file}:{log.mapping.get(f'{group}_{axis}', axis)}"
    others = sorted({f for g, (_, _, f) in parts.items() if f != base_file})
    if others:
        warnings.append(
            f"{', '.join(others)} interpolated (linear) onto the {base_file} timestamps over the "
            f"{t[-1] - t[0]:.3f} s all files cover"
        )
    t = t - t[0]
    meta: dict[str, Any] = {"format": "phyphox", "frame": "enu"}
    device = _device(archive)
    if device:
        meta["device"] = device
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
        meta=meta,
    )


def _read(path: Path, options: LoadOptions) -> ImuLog:
    return read_file(path, options, _read_bytes)


PHYPHOX = register(
    LogFormat(
        name="phyphox",
        label="phyphox export (CSV or zip)",
        suffixes=(),  # claimed by content only
        sniff=_sniff,
        read=_read,
        extra={
            "text": True,
            "read_bytes": _read_bytes,
            "claims_zip": claims,
            "read_zip": read_zip,
        },
    )
)
