"""Parquet logs: a table whose columns are named as a CSV header would be (``t, acc_x, ...``,
``Gyroscope X (deg/s)``, a mapping's names).

The header and the first rows are written as CSV text for the CSV reader's layout, column and
unit detection (:func:`imulab.io.textread.locate`); then every row comes straight from the
table, a batch at a time, its columns cast to what the CSV parser would give
(:func:`imulab.io.formats.text.read_tables`): the same mapping object, unit decisions, checks
and messages as the CSV of the same columns, the same values for float64 and integer columns,
float32 ones widened exactly (the text's shortest decimal would give the nearest double
instead), and memory of one batch beside the log. Timestamp columns are date-times (ns since
the epoch); columns of any other type than numbers, booleans and timestamps (strings, lists)
are left out, with a warning.
"""

from __future__ import annotations

import dataclasses
import io
import itertools
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from imulab.core.log import ImuLog
from imulab.errors import InputError, one_line
from imulab.io.formats import LoadOptions, LogFormat, register
from imulab.io.stream import Prefetch

MAGIC = b"PAR1"
#: Rows per batch (read through a buffered stream, a page at a time: a row group is never
#: decoded whole).
BATCH_ROWS = 1 << 16
#: Rows written as CSV text with the header, for the layout and column detection only.
HEAD_ROWS = 1000


def _sniff(head: bytes, name: str) -> bool:
    return head[:4] == MAGIC


def _open(path: Path) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(path, buffer_size=BATCH_ROWS * 8, pre_buffer=False)
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise InputError(f"{path.name}: not a readable Parquet file ({one_line(exc)})") from None


def _readable(kind: pa.DataType) -> bool:
    """A column type read: numbers, booleans, timestamps."""
    return bool(
        pa.types.is_floating(kind)
        or pa.types.is_integer(kind)
        or pa.types.is_boolean(kind)
        or pa.types.is_timestamp(kind)
    )


def _as_text_column(column: pa.Array) -> pa.Array:
    """A readable column as a CSV writer should see it: numbers as they are, timestamps as
    int64 ns, booleans as int8."""
    kind = column.type
    if pa.types.is_timestamp(kind):
        return pc.cast(pc.cast(column, pa.timestamp("ns", tz=kind.tz)), pa.int64())
    if pa.types.is_boolean(kind):
        return pc.cast(column, pa.int8())
    return column


def _kept(schema: pa.Schema) -> tuple[list[str], list[str]]:
    """(columns read, columns left out) by type."""
    kept = [f.name for f in schema if _readable(f.type)]
    return kept, [f.name for f in schema if not _readable(f.type)]


def _csv(batch: pa.RecordBatch | None, table: pa.Table) -> bytes:
    """The header of ``table`` and the rows of ``batch`` (if any) as CSV text (names quoted
    only when they must be, as a person writes a CSV: pyarrow's writer quotes every name)."""
    buf = io.BytesIO()
    buf.write((",".join(_header_cell(n) for n in table.schema.names) + "\n").encode())
    if batch is not None:
        columns = [_as_text_column(c) for c in batch.columns]
        rows = pa.table(columns, names=batch.schema.names)
        pacsv.write_csv(rows, buf, pacsv.WriteOptions(include_header=False))
    return buf.getvalue()


def _header_cell(name: str) -> str:
    if any(c in name for c in ',"\r\n'):
        return '"' + name.replace('"', '""') + '"'
    return name


def _tables(pf: pq.ParquetFile, columns: list[str], rows: int | None = None) -> Iterator[pa.Table]:
    """The columns' rows (the first ``rows`` of them when given), a batch of BATCH_ROWS at a
    time, as tables."""
    left = rows
    for batch in pf.iter_batches(batch_size=BATCH_ROWS, columns=columns, use_threads=False):
        if left is not None:
            batch = batch.slice(0, left)
            left -= batch.num_rows
        if batch.num_rows:
            yield pa.Table.from_batches([batch])
        if left == 0:
            return


def read(path: Path, options: LoadOptions, rows: int | None = None) -> ImuLog:
    """The log of a Parquet file (see the module docstring), or of its first ``rows`` rows
    when given (what a stream of the file checks its layout, units and rate on); InputError
    naming what is wrong."""
    # lazy: the text format calls back into the loader
    from imulab.io.formats.text import read_tables

    name = options.filename or path.name
    pf = _open(path)
    columns, dropped = _kept(pf.schema_arrow)
    if not columns:
        raise InputError(f"{name}: no numeric column (columns: {', '.join(dropped[:12])})")
    batches = Prefetch(_tables(pf, columns, rows))  # decoded in a thread while the last is copied
    try:
        first = next(batches, None)
        if first is None:
            schema = pa.schema([pf.schema_arrow.field(c) for c in columns])
            first = schema.empty_table()
        head = _csv(first.slice(0, HEAD_ROWS).to_batches()[0] if first.num_rows else None, first)
        rest = itertools.chain([first] if first.num_rows else [], batches)
        log = read_tables(head, rest, name, options.mapping, options.max_rows)
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{name}: cannot be read ({one_line(exc)})") from None
    finally:
        batches.close()
    if dropped:
        shown = ", ".join(dropped[:8]) + (", ..." if len(dropped) > 8 else "")
        note = f"Parquet columns of a non-numeric type left out: {shown}"
        log = dataclasses.replace(log, warnings=(*log.warnings, note))
    return log


PARQUET = register(LogFormat("parquet", "Parquet table", (".parquet", ".pq"), _sniff, read))


def read_head(path: str | Path, mapping: dict[str, Any] | None, rows: int) -> ImuLog:
    """The log of the first ``rows`` rows of a Parquet file, read and finished as
    :func:`imulab.io.loader.load` reads the whole file (what ``imulab allan`` checks before it
    streams a long log)."""
    from imulab.io.normalize import finish  # lazy, as read_tables: normalize is the loader's

    p = Path(path)
    options = LoadOptions(mapping=mapping, filename=p.name)
    return finish(read(p, options, rows), mapping, PARQUET.name)
