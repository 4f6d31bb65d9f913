"""Parquet logs: a table whose columns are named as a CSV header would be (``t, acc_x, ...``,
``Gyroscope X (deg/s)``, a mapping's names).

The table is read a batch of rows at a time and each batch written as CSV text with pyarrow
(the shortest decimal that parses back to the same double, so values arrive bit for bit), and
that text goes through the chunked CSV reader (:func:`imulab.io.formats.text.read_text_chunks`):
column detection, the mapping object, unit decisions and every check are the CSV's, and memory
is a batch, never the whole table in text. Timestamp columns become int64 ns since the epoch
(as the DataFrame reader does), booleans 0 / 1; columns of any other type (strings, lists) are
left out, with a warning.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Iterator
from pathlib import Path

import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv
import pyarrow.parquet as pq

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.formats import LoadOptions, LogFormat, register
from imulab.io.stream import Prefetch

MAGIC = b"PAR1"
#: Rows per batch written as text: about 4 to 8 MiB of CSV for an IMU log's 10 to 20 columns
#: (read through a buffered stream, a page at a time: a row group is never decoded whole).
BATCH_ROWS = 1 << 16


def _one_line(exc: BaseException) -> str:
    """pyarrow's message on one line (some end in a line break)."""
    return " ".join(str(exc).split())


def _sniff(head: bytes, name: str) -> bool:
    return head[:4] == MAGIC


def _open(path: Path) -> pq.ParquetFile:
    try:
        return pq.ParquetFile(path, buffer_size=BATCH_ROWS * 8, pre_buffer=False)
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise InputError(f"{path.name}: not a readable Parquet file ({_one_line(exc)})") from None


def _as_text_column(column: pa.Array) -> pa.Array | None:
    """The column as a CSV writer should see it: numbers as they are, timestamps as int64 ns,
    booleans as int8; None for any other type."""
    kind = column.type
    if pa.types.is_floating(kind) or pa.types.is_integer(kind):
        return column
    if pa.types.is_timestamp(kind):
        return pc.cast(pc.cast(column, pa.timestamp("ns", tz=kind.tz)), pa.int64())
    if pa.types.is_boolean(kind):
        return pc.cast(column, pa.int8())
    return None


def _kept(schema: pa.Schema) -> tuple[list[str], list[str]]:
    """(columns read, columns left out) by type."""
    kept: list[str] = []
    dropped: list[str] = []
    for field in schema:
        t = field.type
        usable = (
            pa.types.is_floating(t)
            or pa.types.is_integer(t)
            or pa.types.is_timestamp(t)
            or pa.types.is_boolean(t)
        )
        (kept if usable else dropped).append(field.name)
    return kept, dropped


def _csv(batch: pa.RecordBatch, header: bool) -> bytes:
    """The batch as CSV text, with its header line first when asked (names quoted only when
    they must be, as a person writes a CSV: pyarrow's writer quotes every name)."""
    columns = [_as_text_column(c) for c in batch.columns]
    table = pa.table(columns, names=batch.schema.names)
    buf = io.BytesIO()
    if header:
        buf.write((",".join(_header_cell(n) for n in batch.schema.names) + "\n").encode())
    pacsv.write_csv(table, buf, pacsv.WriteOptions(include_header=False))
    return buf.getvalue()


def _header_cell(name: str) -> str:
    if any(c in name for c in ',"\r\n'):
        return '"' + name.replace('"', '""') + '"'
    return name


def _chunks(pf: pq.ParquetFile, columns: list[str]) -> Iterator[tuple[bytes, int, bool]]:
    """(CSV text, its line breaks, is it the last) of each batch of rows, the header in the
    first; one chunk of only the header for a table without rows."""
    batches = pf.iter_batches(batch_size=BATCH_ROWS, columns=columns, use_threads=False)
    first = True
    pending: tuple[bytes, int] | None = None
    for batch in batches:
        text = _csv(batch, header=first)
        if pending is not None:
            yield pending[0], pending[1], False
        pending = (text, batch.num_rows + (1 if first else 0))
        first = False
    if pending is None:
        schema = pa.schema([pf.schema_arrow.field(c) for c in columns])
        header = _csv(pa.RecordBatch.from_pylist([], schema=schema), True)
        pending = (header, 1)
    yield pending[0], pending[1], True


def read(path: Path, options: LoadOptions) -> ImuLog:
    """The log of a Parquet file (see the module docstring); InputError naming what is wrong."""
    # lazy: the text format calls back into the loader
    from imulab.io.formats.text import read_text_chunks
    from imulab.io.loader import load_text

    name = options.filename or path.name
    pf = _open(path)
    columns, dropped = _kept(pf.schema_arrow)
    if not columns:
        raise InputError(f"{name}: no numeric column (columns: {', '.join(dropped[:12])})")
    chunks = Prefetch(_chunks(pf, columns))  # text written in a thread while chunks are parsed
    try:
        head, _, last = next(chunks)
        if last:
            log = load_text(head, name, options.mapping, options.max_rows)[0]
        else:
            log = read_text_chunks(head, chunks, name, options.mapping, options.max_rows)[0]
    except (OSError, pa.ArrowException) as exc:
        raise InputError(f"{name}: cannot be read ({_one_line(exc)})") from None
    finally:
        chunks.close()
    if dropped:
        shown = ", ".join(dropped[:8]) + (", ..." if len(dropped) > 8 else "")
        note = f"Parquet columns of a non-numeric type left out: {shown}"
        log = dataclasses.replace(log, warnings=(*log.warnings, note))
    return log


PARQUET = register(LogFormat("parquet", "Parquet table", (".parquet", ".pq"), _sniff, read))
