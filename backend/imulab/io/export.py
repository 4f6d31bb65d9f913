"""Write an :class:`ImuLog` as CSV or CSV.gz that :func:`imulab.io.loader.load` reads back exactly.

Layout: ``# `` comment lines, a ``# units: t=s acc=m/s^2 gyr=rad/s mag=uT`` line (the units the
values are in: SI, mag "unknown" when its source unit was not known), then the
header ``t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z,qw,qx,qy,qz`` (only the groups
present), ``movement`` (0/1) if present, then the ``extra`` columns. Values are SI (t s, acc m/s^2,
gyr rad/s, mag uT or as loaded) and written as the shortest decimal that parses back to the same
double (pyarrow's formatter), NaN as ``nan``. Every cell is a number, so no cell can start a
spreadsheet formula; comments are prefixed with ``# `` and stripped of line breaks.
"""

from __future__ import annotations

import io
import re
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import IO

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv

from imulab.core.log import QUAT, ImuLog, channel_names
from imulab.errors import InputError
from imulab.io.columns import UNIT_SCALE, parse_column
from imulab.io.compression import compressed_as_named

_EXTRA_NAME = re.compile(r"[A-Za-z][A-Za-z0-9_]{0,63}")
_RESERVED = frozenset(["t", "movement", *QUAT, *channel_names()])


def _columns(log: ImuLog, extra: Mapping[str, np.ndarray] | None) -> dict[str, np.ndarray]:
    """The log's columns (:meth:`ImuLog.to_columns`, movement as int8 0/1), then ``extra``."""
    cols = log.to_columns()
    if "movement" in cols:
        cols["movement"] = cols["movement"].astype(np.int8)
    for name, values in (extra or {}).items():
        cols[name] = _extra_column(name, values, cols, log.n)
    return cols


def _extra_column(
    name: object, values: np.ndarray, cols: Mapping[str, np.ndarray], n: int
) -> np.ndarray:
    """The (n,) numeric array of an ``extra`` column (bool as int8); InputError on a bad name,
    a clash with a log column, a wrong shape or a non-numeric dtype."""
    if not isinstance(name, str) or not _EXTRA_NAME.fullmatch(name):
        raise InputError(
            f"extra column name {name!r} must be a letter then letters, digits or _ "
            "(at most 64 characters)"
        )
    if name in cols or name in _RESERVED or parse_column(name) is not None:
        raise InputError(
            f"extra column {name!r} clashes with a log column (the loader would read it as one)"
        )
    arr = np.asarray(values)
    if arr.shape != (n,):
        raise InputError(f"extra column {name!r} has shape {arr.shape}, expected ({n},)")
    if arr.dtype == bool:
        return arr.astype(np.int8)
    if not np.issubdtype(arr.dtype, np.number):
        raise InputError(f"extra column {name!r} must be numeric, not {arr.dtype}")
    return arr


def _comment_lines(log: ImuLog, comments: Iterable[str]) -> list[str]:
    lines = []
    for comment in comments:
        text = re.sub(r"[\r\n\x00-\x1f\x7f]+", " ", str(comment)).strip()
        lines.append(f"# {text}" if text else "#")
    lines.append("# units: " + " ".join(f"{g}={u}" for g, u in si_units(log).items()))
    return lines


def si_units(log: ImuLog) -> dict[str, str]:
    """The unit each channel group of ``log`` holds now (after the loader's conversion):
    t s, acc m/s^2, gyr rad/s, mag uT (or "unknown" when the source unit was not known)."""
    out = {"t": "s"}
    for group, unit in (("acc", "m/s^2"), ("gyr", "rad/s"), ("mag", "uT")):
        if log.sensor(group) is not None:
            known = group != "mag" or log.units.get("mag", "uT") in UNIT_SCALE["mag"]
            out[group] = unit if known else "unknown"
    return out


def to_csv_bytes(
    log: ImuLog,
    comments: Iterable[str] = (),
    extra: Mapping[str, np.ndarray] | None = None,
) -> bytes:
    """The CSV text of ``log`` as UTF-8 bytes (uncompressed); see the module docstring."""
    cols = _columns(log, extra)
    head = "".join(line + "\n" for line in _comment_lines(log, comments))
    head += ",".join(cols) + "\n"
    table = pa.table({name: pa.array(values) for name, values in cols.items()})
    buf = io.BytesIO()
    buf.write(head.encode("utf-8"))
    pacsv.write_csv(
        table, buf, pacsv.WriteOptions(include_header=False, quoting_style="none", delimiter=",")
    )
    return buf.getvalue()


def write_csv(
    path_or_buffer: str | Path | IO[bytes],
    log: ImuLog,
    comments: Iterable[str] = (),
    extra: Mapping[str, np.ndarray] | None = None,
) -> None:
    """Write ``log`` as CSV; compressed when the path's name ends in ``.gz``, ``.xz``, ``.bz2``
    or ``.zst``; InputError for a name of a format that is not text (``.parquet``, ...).

    Parameters
    ----------
    path_or_buffer:
        Destination path, or a binary file object (written uncompressed).
    log:
        The log; t (n,) s, sensors (n, 3) SI, q_ref (n, 4) wxyz, movement (n,) bool.
    comments:
        Lines written first, each as ``# <text>`` with line breaks replaced by spaces.
    extra:
        Additional numeric columns {name: (n,) array} appended after the log's columns.
    """
    data = to_csv_bytes(log, comments, extra)
    if isinstance(path_or_buffer, (str, Path)):
        path = Path(path_or_buffer)
        data = compressed_as_named(path.name, data)
        try:
            path.write_bytes(data)
        except OSError as exc:
            raise InputError(f"cannot write {path}: {exc.strerror}") from None
        return
    path_or_buffer.write(data)
