"""PX4 logs converted to CSV (``ulog2csv``): ``sensor_combined`` and ``vehicle_attitude``.

``sensor_combined``: ``timestamp`` (us since boot), ``gyro_rad[0..2]`` (rad/s) and
``accelerometer_m_s2[0..2]`` (m/s^2) in the FRD body frame; ``vehicle_attitude``: ``q[0..3]``
(Hamilton wxyz) rotating FRD body vectors into NED. One CSV with these columns, or a zip holding
``*_sensor_combined_0.csv`` and ``*_vehicle_attitude_0.csv`` (the attitude interpolated onto the
sensor timestamps, NaN outside its span). Everything is converted to FLU / ENU with
:func:`imulab.core.frames.ned_log_to_enu`.
"""

from __future__ import annotations

import zipfile
from dataclasses import replace
from pathlib import Path, PurePosixPath

import numpy as np

from imulab.core.frames import ned_log_to_enu
from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.formats import LoadOptions, LogFormat, register
from imulab.io.formats.text import read_file, read_text
from imulab.io.stream import Budget

_MARKS = (b"gyro_rad[0]", b"accelerometer_m_s2[0]")


def _sniff(head: bytes, name: str) -> bool:
    """The header line names PX4 fields (text only: a zip or gzip head is not claimed)."""
    first = head.split(b"\n", 1)[0]
    return b"\0" not in first and head[:2] != b"PK" and any(m in first for m in _MARKS)


def to_enu(log: ImuLog, what: str) -> ImuLog:
    """The PX4 log ``log`` (FRD body, NED reference) in FLU / ENU, with a warning."""
    acc, gyr, mag, q = ned_log_to_enu(log.acc, log.gyr, log.mag, log.q_ref, body_frd=True)
    note = f"{what}: PX4 frames converted, sensors FRD -> FLU (x, -y, -z)"
    if q is not None:
        note += " and the attitude NED -> ENU"
    return replace(
        log,
        acc=acc,
        gyr=gyr,
        mag=mag,
        q_ref=q,
        warnings=(*log.warnings, note),
        meta={**log.meta, "format": "px4-csv", "frame": "ned"},
    )


def _read_bytes(data: bytes, name: str, options: LoadOptions) -> tuple[ImuLog, float]:
    log, t0 = read_text(data, name, options.mapping, options.max_rows)
    if (options.mapping or {}).get("frame") == "enu":
        return replace(log, meta={**log.meta, "format": "px4-csv"}), t0
    return to_enu(log, name), t0


def claims(archive: zipfile.ZipFile, members: dict[str, zipfile.ZipInfo]) -> bool:
    """True for a zip of ulog2csv files holding ``sensor_combined``."""
    return any("sensor_combined" in key for key in members)


def read_zip(
    archive: zipfile.ZipFile,
    members: dict[str, zipfile.ZipInfo],
    name: str,
    max_rows: int | None,
    limit: Budget,
) -> ImuLog:
    """``sensor_combined`` with ``vehicle_attitude`` (when present) on the sensor timestamps."""
    # lazy: archive imports the format registry
    from imulab.io.archive import _read_member

    def pick(word: str) -> zipfile.ZipInfo | None:
        keys = sorted(k for k in members if word in k)
        return members[keys[0]] if keys else None

    sensors = pick("sensor_combined")
    if sensors is None:  # pragma: no cover - claims() checked it
        raise InputError(f"{name}: no sensor_combined CSV")
    file = PurePosixPath(sensors.filename).name
    log, t0 = read_text(_read_member(archive, sensors, name, limit), file, None, max_rows)
    attitude = pick("vehicle_attitude")
    warnings = list(log.warnings)
    q_ref = None
    mapping = dict(log.mapping)
    if attitude is not None:
        afile = PurePosixPath(attitude.filename).name
        cols = {"t": "timestamp", "qw": "q[0]", "qx": "q[1]", "qy": "q[2]", "qz": "q[3]"}
        data = _read_member(archive, attitude, name, limit)
        att, a0 = _attitude(data, afile, cols)
        q_ref = _interp_q(log.t, att[0] + (a0 - t0), att[1])
        mapping.update({k: f"{afile}:{v}" for k, v in cols.items() if k != "t"})
        warnings.append(f"{afile} interpolated onto the {file} timestamps (NaN outside its span)")
    merged = replace(log, q_ref=q_ref, mapping=mapping, warnings=tuple(warnings), source=name)
    return to_enu(merged, name)


def _attitude(
    data: bytes, file: str, cols: dict[str, str]
) -> tuple[tuple[np.ndarray, np.ndarray], float]:
    """((t s from its first sample, q (m, 4)), first timestamp in s) of a vehicle_attitude CSV."""
    import io

    import pyarrow as pa
    import pyarrow.csv as pacsv

    try:
        table = pacsv.read_csv(
            io.BytesIO(data),
            convert_options=pacsv.ConvertOptions(
                include_columns=list(cols.values()), column_types={"timestamp": pa.int64()}
            ),
        )
    except (pa.ArrowInvalid, KeyError) as exc:
        raise InputError(f"{file}: cannot be read ({str(exc).splitlines()[0]})") from None
    us = table["timestamp"].to_numpy()
    q = np.column_stack([table[cols[k]].to_numpy() for k in ("qw", "qx", "qy", "qz")])
    return ((us - us[0]) * 1e-6, q.astype(np.float64)), float(us[0]) * 1e-6


def _interp_q(t: np.ndarray, tq: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Quaternions (m, 4) at times tq interpolated to t (normalized lerp, sign-continuous)."""
    flip = np.cumsum(np.r_[0, np.sum(q[1:] * q[:-1], axis=1) < 0]) % 2
    q = q * np.where(flip, -1.0, 1.0)[:, None]
    out = np.column_stack([np.interp(t, tq, q[:, i], left=np.nan, right=np.nan) for i in range(4)])
    return out / np.linalg.norm(out, axis=1, keepdims=True)


def _read(path: Path, options: LoadOptions) -> ImuLog:
    return read_file(path, options, _read_bytes)


PX4_CSV = register(
    LogFormat(
        name="px4-csv",
        label="PX4 log as CSV (ulog2csv: sensor_combined, vehicle_attitude)",
        suffixes=(),  # claimed by content only
        sniff=_sniff,
        read=_read,
        extra={"text": True, "read_bytes": _read_bytes, "claims_zip": claims, "read_zip": read_zip},
    )
)
