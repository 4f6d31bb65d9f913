"""``imulab allan FILE.parquet`` in bounded memory: which Parquet logs are streamed, and how.

A Parquet log in imulab's layout (columns ``acc_x`` .. ``gyr_z`` in SI units, an optional ``t``)
is read column by column in batches and streamed through the C core twice
(:func:`imulab.core.allan_stream.allan_deviation_chunked`), so a log larger than memory works.
Whether a log is in that layout is not taken from its column names alone: the loader reads its
first :data:`HEAD_ROWS` rows as it would read the whole file, and the log is streamed only when
it read every sensor column of a full triad as it stands (the same name, SI units, no frame
conversion, updated every sample); its rate is then the loader's of those rows (1 / their median
time step: time in microseconds is fine) and its warnings theirs. Any other log (acc in g, gyr
in deg/s, a column named otherwise, a missing axis) is read by the loader in memory, as its CSV
would be, so the numbers and warnings are the same. A magnetometer triad read as it stands (uT,
its own every sample) is streamed too; one held between updates is left out, with a note. A log
of one sensor column (``gyr_x`` alone, which the loader cannot read) is streamed as SI; its rate
comes from ``--rate``, the schema metadata key ``rate`` or the ``t`` column (its unit guessed
from its median step, as the loader does). The streamed ``t`` is checked to increase, batch by
batch.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

from imulab.core.allan import AllanResult
from imulab.core.allan_stream import ChunkSource, Progress, allan_deviation_chunked
from imulab.errors import InputError, one_line
from imulab.io.columns import UNIT_SCALE
from imulab.io.timebase import guess_time_unit, median_step_of

#: Sensors streamed, with the SI unit of their samples.
SENSOR_UNITS = {"acc": "m/s^2", "gyr": "rad/s"}
AXES = ("x", "y", "z")
#: Rows per batch read from a Parquet column (8 MiB of float64).
BATCH_ROWS = 1 << 20
#: Rows the loader reads to decide whether a log is streamed; a log of at most this many rows
#: is read by the loader whole (the same reading as its CSV).
HEAD_ROWS = 100_000


@dataclass(frozen=True)
class ParquetLog:
    """What `imulab allan` needs of a streamed Parquet log: its size, rate and sensor columns."""

    path: Path
    n: int
    rate: float
    columns: dict[str, list[str]]  # sensor -> its column names, in axis order
    warnings: tuple[str, ...] = ()
    has_time: bool = False  # a t column, checked to increase while streamed

    @property
    def duration(self) -> float:
        """Seconds from the first sample to the last at the rate, (n - 1) / rate."""
        return (self.n - 1) / self.rate

    @property
    def mapping(self) -> dict[str, str]:
        """As ImuLog's: which column fed each channel (the same names here)."""
        return {c: c for cols in self.columns.values() for c in cols}


def is_parquet(path: str | Path) -> bool:
    """True when the file starts with the Parquet magic ``PAR1``."""
    try:
        with open(path, "rb") as fh:
            return fh.read(4) == b"PAR1"
    except OSError:
        return False


def _open(path: Path) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(path, buffer_size=BATCH_ROWS * 8, pre_buffer=False)
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise InputError(f"{path}: not a readable Parquet file ({one_line(exc, 200)})") from None


def batches(path: Path, column: str) -> Iterator[np.ndarray]:
    """The float64 values (k,) of one column, BATCH_ROWS at a time (only that column is read);
    InputError naming the column and where, if a page of it is damaged or not numbers."""
    pf = _open(path)
    done = 0
    try:
        for batch in pf.iter_batches(batch_size=BATCH_ROWS, columns=[column], use_threads=False):
            col = batch.column(0)
            if col.null_count:
                raise InputError(f"{path}: column {column} has {col.null_count} missing values")
            values = np.asarray(col.to_numpy(zero_copy_only=False), dtype=np.float64)
            yield values
            done += values.size
    except InputError:
        raise
    except (OSError, ValueError, TypeError, pa.ArrowException) as exc:
        raise InputError(
            f"{path}: column {column} cannot be read after row {done:,} ({one_line(exc, 200)}): "
            "the file is damaged or the column is not numbers"
        ) from None


def check_time(path: Path) -> None:
    """InputError naming the first row (counted from 1) where column t is not finite or does
    not increase; one batch of t in memory at a time."""
    last, row = -math.inf, 0
    for t in batches(path, "t"):
        steps = np.diff(t, prepend=last)
        bad = np.flatnonzero(~(steps > 0.0))  # NaN fails too
        if bad.size:
            i = int(bad[0])
            before = last if i == 0 else float(t[i - 1])
            what = "is not a number" if not math.isfinite(t[i]) else "does not increase"
            raise InputError(
                f"{path}: time {what} at row {row + i + 1:,} (t = {float(t[i])!r} after "
                f"{before!r}): the time column must increase from row to row"
            )
        last, row = float(t[-1]), row + t.size


def _sensor_columns(names: list[str]) -> dict[str, list[str]]:
    """sensor -> the columns acc_x .. gyr_z of ``names`` it has, in axis order (sensors with
    none left out)."""
    found = {s: [f"{s}_{a}" for a in AXES if f"{s}_{a}" in names] for s in SENSOR_UNITS}
    return {s: c for s, c in found.items() if c}


def _read_as_is(head: Any, columns: dict[str, list[str]]) -> bool:
    """Whether the loader's log of the first rows, ``head`` (an ImuLog), read every column of
    ``columns`` unchanged: the same name, SI units (uT for mag), no frame conversion, every
    sample its own."""
    for sensor, cols in columns.items():
        unit = SENSOR_UNITS.get(sensor, "uT")
        if head.units.get(sensor) != unit or sensor in head.updates:
            return False
        if any(head.mapping.get(c) != c for c in cols):
            return False
    return head.meta.get("frame", "enu") == "enu"


def _rate_of(path: Path, pf: pq.ParquetFile, n: int, names: list[str]) -> tuple[float, list[str]]:
    """Rate (Hz) of a log streamed without the loader's check (one column, or
    :func:`open_parquet`) from the schema metadata ``rate`` or its t column: (n - 1) over t's
    span, in the unit guessed from the median step of its first rows; and the note of a
    guessed unit."""
    meta = pf.schema_arrow.metadata or {}
    if b"rate" in meta:
        try:
            return float(meta[b"rate"]), []
        except ValueError:
            raise InputError(f"{path}: metadata rate {meta[b'rate']!r} is not a number") from None
    if "t" not in names or n < 2:
        raise InputError(f"{path}: no t column and no rate metadata: give --rate HZ")
    first = next(batches(path, "t"))[:HEAD_ROWS]
    t0, t1 = float(first[0]), _last_time(path, pf)
    span = t1 - t0
    if not math.isfinite(span) or span <= 0.0 or first.size < 2:
        raise InputError(f"{path}: column t does not increase (t from {t0} to {t1})")
    step = median_step_of(first)
    unit = guess_time_unit(step, canonical=True)
    notes = []
    if unit != "s":
        notes.append(f"time column 't' has no unit: read as {unit} from its median step {step:.6g}")
    return (n - 1) / (span * UNIT_SCALE["t"][unit]), notes


def _last_time(path: Path, pf: pq.ParquetFile) -> float:
    """The last value of column t: its last row group's maximum when the file has statistics
    (t increases: check_time says so when it does not), else a pass over t."""
    meta = pf.metadata
    group = meta.row_group(meta.num_row_groups - 1)
    stats = group.column(pf.schema_arrow.get_field_index("t")).statistics
    if stats is not None and stats.has_min_max:
        return float(stats.max)
    last = math.nan
    for chunk in batches(path, "t"):
        last = float(chunk[-1])
    return last


def stream_plan(path: str | Path, rate: float | None) -> ParquetLog | None:
    """The streamed reading of a Parquet log (see the module docstring), or None when the
    loader reads it in memory (a log of at most HEAD_ROWS rows, or not in imulab's layout).
    ``rate`` (Hz): --rate, for a log without a t column."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.io.formats.parquet import read_head

    p = Path(path)
    pf = _open(p)
    names = list(pf.schema_arrow.names)
    n = int(pf.metadata.num_rows)
    columns = _sensor_columns(names)
    streamed = [c for cols in columns.values() for c in cols]
    if len(streamed) == 1 and set(names) <= {"t", *streamed}:  # one channel: SI, as documented
        warnings: list[str] = []
        if rate is None:
            rate, warnings = _rate_of(p, pf, n, names)
        return ParquetLog(p, n, float(rate), columns, tuple(warnings), has_time="t" in names)
    if n <= HEAD_ROWS or not columns or any(len(c) != len(AXES) for c in columns.values()):
        return None
    given = {"rate": rate} if rate is not None else None  # beside a t column: the warning
    head = read_head(p, given, HEAD_ROWS)
    if not _read_as_is(head, columns):
        return None
    notes = list(head.warnings)
    mag = [f"mag_{a}" for a in AXES]
    if set(mag) <= set(names):  # streamed too when read as it stands; else said, not guessed
        if _read_as_is(head, {"mag": mag}):
            columns["mag"] = mag
        else:
            notes.append(
                "mag is left out of the streamed reading (held between updates, or not in uT, "
                "in the first rows); any --units option (--units acc=m/s^2) reads the log whole "
                "with the loader, mag included"
            )
    return ParquetLog(p, n, float(head.rate), columns, tuple(notes), has_time="t" in names)


def open_parquet(path: str | Path, rate: float | None) -> ParquetLog:
    """The streamed reading of any Parquet log with acc_* / gyr_* columns, as
    :func:`stream_plan` would stream it (for tests and the bench: no loader check)."""
    p = Path(path)
    pf = _open(p)
    names = list(pf.schema_arrow.names)
    n = int(pf.metadata.num_rows)
    columns = _sensor_columns(names)
    if not columns:
        raise InputError(
            f"{p}: no accelerometer or gyroscope columns (expected acc_x..acc_z, gyr_x..gyr_z; "
            f"found {', '.join(names[:12])})"
        )
    warnings: list[str] = []
    if rate is None:
        rate, warnings = _rate_of(p, pf, n, names)
    return ParquetLog(p, n, float(rate), columns, tuple(warnings), has_time="t" in names)


def stream_sensor(
    log: ParquetLog, sensor: str, taus: Any, progress: Progress | None = None
) -> AllanResult:
    """The Allan deviation of one sensor's columns of ``log``, streamed in bounded memory (two
    passes over each column; ``progress`` counts their samples). Call :func:`check_time` first
    when ``log.has_time``."""

    def source(col: str) -> ChunkSource:
        return lambda: batches(log.path, col)

    columns = log.columns[sensor]
    return allan_deviation_chunked(
        [source(c) for c in columns], log.n, log.rate, taus, progress=progress
    )
