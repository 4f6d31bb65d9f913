"""Delimited text logs (CSV, TSV, whitespace; plain or gzip): the format the others fall back to."""

from __future__ import annotations

from collections import Counter, deque
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa

from imulab.core.log import ImuLog
from imulab.errors import TooManySamples
from imulab.io.channels import choose_columns
from imulab.io.formats import LoadOptions, LogFormat, register
from imulab.io.normalize import build
from imulab.io.numeric_csv import Chunk
from imulab.io.parsed_columns import Parsed, fill_columns
from imulab.io.stream import Piece
from imulab.io.textread import (
    PARSE_POOL,
    RowLines,
    Text,
    clean,
    locate,
    no_data,
    parse,
    parse_chunk,
    trailing_notes,
    unique,
)


def read_text(
    data: bytes,
    name: str,
    mapping: Mapping[str, Any] | None = None,
    max_rows: int | None = None,
) -> tuple[ImuLog, float]:
    """Parse decompressed text ``data`` into a log and its first timestamp in s as written.

    Steps: find the header and delimiter, choose the column of each channel (header names, then
    the mapping), parse those columns, convert time and units to SI and check the result.
    """
    text = locate(data, name, mapping)
    warnings: list[str] = list(text.notes)
    if text.decimal_comma:
        warnings.append("decimal commas read as decimal points")
    channels, units = choose_columns(text, mapping, warnings)
    result = build(
        text, Parsed(parse(text, channels, max_rows, warnings)), channels, units, mapping, warnings
    )
    PARSE_POOL.release_unused()  # the parse's pages go back now
    return result


def read_text_chunks(
    head: bytes,
    rest: Iterator[Piece],
    name: str,
    mapping: Mapping[str, Any] | None = None,
    max_rows: int | None = None,
) -> tuple[ImuLog, float]:
    """:func:`read_text` for a text given as line-aligned chunks (``head``, then ``rest``):
    the header, delimiter and columns come from the first chunk; each chunk is parsed as it
    arrives (its lines numbered as in the file) and dropped, so memory is the parsed columns
    plus one chunk, never the whole text. The same log as :func:`read_text` on the joined text.
    """
    utf16 = head[:2] in (b"\xff\xfe", b"\xfe\xff")  # line breaks are two bytes: not cut here
    text = None if utf16 else locate(head, name, mapping)
    if text is None or text.rewritten:  # or a layout rewritten as a table (Android streaming)
        return read_text(head + b"".join(c for c, *_ in rest), name, mapping, max_rows)
    warnings: list[str] = list(text.notes)
    if text.decimal_comma:
        warnings.append("decimal commas read as decimal points")
    channels, units = choose_columns(text, mapping, warnings)
    stacks = Stacks(column_groups(text, channels), max_rows)
    tables, lines = _parse_chunks(text, rest, channels, max_rows, warnings, stacks)
    found = replace(text, row_lines=lines)
    parsed = Parsed(_join(tables, found), stacks.finish())
    return build(found, parsed, channels, units, mapping, warnings)


def read_tables(
    head: bytes,
    tables: Iterator[pa.Table],
    name: str,
    mapping: Mapping[str, Any] | None = None,
    max_rows: int | None = None,
) -> ImuLog:
    """:func:`read_text_chunks` for rows that come as tables (a Parquet file's batches), not
    text: the layout, columns and units come from ``head`` (the CSV text of the header and a
    few rows, as :func:`locate` reads any CSV); every row comes from ``tables``, whose columns
    are the header's in order, cast to what the CSV parser gives (sensor columns float64,
    movement as text, the time as it is: integers int64, decimals float64, date-times
    timestamps); row i is line i + 2 in messages, as in the CSV. Then the same checks and
    conversions as a CSV (:func:`build`)."""
    text = locate(head, name, mapping)
    warnings: list[str] = list(text.notes)
    channels, units = choose_columns(text, mapping, warnings)
    stacks = Stacks(column_groups(text, channels), max_rows)
    names = unique(text.names)
    used = sorted(set(channels.values()))
    kept: list[pa.Table] = []
    lines = RowLines()
    rows = 0
    for table in tables:
        part = pa.table({names[i]: _as_parsed(table.column(i), i, channels) for i in used})
        lines.add_run(rows, text.line_offset + text.header_line + 1 + rows)
        rows += part.num_rows
        if max_rows is not None and rows > max_rows:
            raise TooManySamples.rows(name, max_rows)
        kept.append(stacks.add(Chunk(part, part.num_rows)))
    found = replace(text, row_lines=lines)
    parsed = Parsed(_join(kept, found), stacks.finish())
    return build(found, parsed, channels, units, mapping, warnings)[0]


def _as_parsed(column: Any, index: int, channels: dict[str, int]) -> Any:
    """Column ``index`` of a table as :func:`parse` would give it from text."""
    if index == channels.get("movement"):
        return column.cast(pa.string())
    if index != channels.get("t"):
        return column.cast(pa.float64())
    kind = column.type
    if pa.types.is_timestamp(kind):
        return column
    if pa.types.is_integer(kind) or pa.types.is_boolean(kind):
        return column.cast(pa.int64())
    return column.cast(pa.float64())


def column_groups(text: Text, channels: dict[str, int]) -> list[tuple[str, ...]]:
    """The columns of each sensor triad and of the quaternion as :func:`build` takes them,
    where no other channel reads them too."""
    names = unique(text.names)
    reads = Counter(names[i] for i in channels.values())
    groups = []
    for keys in (*(tuple(f"{s}_{a}" for a in "xyz") for s in ("acc", "gyr", "mag")), _QUAT):
        if all(k in channels for k in keys):
            cols = tuple(names[channels[k]] for k in keys)
            if all(reads[c] == 1 for c in cols):
                groups.append(cols)
    return groups


_QUAT = ("qw", "qx", "qy", "qz")


class Stacks:
    """The (n, k) float64 arrays of column groups (a sensor's x, y, z), filled chunk by chunk.

    Each chunk's columns are copied into place and dropped from its table at once, so a long
    text never holds its parsed columns twice. With a row limit the arrays are allocated at
    that size up front (``np.empty``: pages are resident only once written); without one they
    start at four times the first chunk's rows and double when full (a copy of one group at a
    time; joining per-chunk blocks at the end held the log twice, as glibc kept the freed blocks:
    1.2 GB instead of 0.8 GB for a 5 M-row file). Either way they are cut to the rows read at
    the end (a shrink, no copy).
    """

    #: Rows of a group's first array without a row limit, at least (and 4 x the first chunk's).
    FIRST_ROWS = 1024

    def __init__(self, groups: list[tuple[str, ...]], max_rows: int | None) -> None:
        self.groups = groups
        self.capacity = max_rows
        self.arrays: dict[tuple[str, ...], np.ndarray] = {}
        self.rows = 0

    def _room(self, cols: tuple[str, ...], m: int) -> np.ndarray:
        """The array of group cols, with room for m more rows."""
        need = self.rows + m
        arr = self.arrays.get(cols)
        if arr is None:
            size = self.capacity if self.capacity is not None else max(4 * need, self.FIRST_ROWS)
            arr = self.arrays[cols] = np.empty((size, len(cols)))
        elif need > arr.shape[0]:  # no row limit: doubled (np.empty: no zero fill)
            grown = np.empty((max(need, 2 * arr.shape[0]), len(cols)))
            grown[: self.rows] = arr[: self.rows]
            arr = self.arrays[cols] = grown
        return arr

    def add(self, chunk: Chunk) -> pa.Table:
        """Copy the groups' columns of ``chunk`` in (a block copy of an array the compiled
        parse filled, else column by column from its table); its table without them."""
        m = chunk.num_rows
        table = chunk.table
        if self.capacity is not None and self.rows + m > self.capacity:
            return table  # over the row limit: the caller refuses the file
        for cols in self.groups:
            room = self._room(cols, m)
            block = chunk.groups.get(cols)
            if block is not None:
                room[self.rows : self.rows + m] = block
            else:
                fill_columns(room, table, cols, self.rows)
                table = table.drop_columns(list(cols))
        self.rows += m
        return table

    def finish(self) -> dict[tuple[str, ...], np.ndarray]:
        """The arrays, each of the rows added (C-contiguous, owning their data)."""
        out: dict[tuple[str, ...], np.ndarray] = {}
        for cols in self.groups:
            arr = self.arrays.pop(cols, None)
            if arr is None:
                arr = np.empty((0, len(cols)))
            arr.resize((self.rows, len(cols)), refcheck=False)  # shrinks: no copy
            out[cols] = arr
        return out


def _parse_chunks(
    first: Text,
    rest: Iterator[Piece],
    channels: dict[str, int],
    max_rows: int | None,
    warnings: list[str],
    stacks: Stacks,
) -> tuple[list[pa.Table], RowLines]:
    """Each chunk's parsed table (``first`` located, then ``rest`` as it comes; the columns
    of ``stacks``' groups go into it) and where their rows are in the file; InputError 413 as
    soon as the rows pass ``max_rows``.

    A pipeline one chunk deep: a helper thread parses the next chunk (the compiled parse or
    pyarrow, without the GIL) while this one copies the current chunk's columns into the
    stacks, and the text thread decompresses the one after. Results are taken in file order,
    so warnings and the first error are those of a sequential read.
    """
    tables: list[pa.Table] = []
    lines = RowLines()
    rows = 0
    breaks0 = first.data.count(b"\n")
    with ThreadPoolExecutor(max_workers=PARSE_AHEAD, thread_name_prefix="imulab-parse") as pool:
        queue = deque([_submit(pool, first, breaks0, False, [], channels, stacks.groups)])
        offset, more, failed = first.line_offset + breaks0, True, None
        while queue:
            text, breaks, future, notes = queue.popleft()
            while more and len(queue) < PARSE_AHEAD:  # the next chunks parse meanwhile
                try:
                    following = _next_text(first, rest, offset)
                except Exception as exc:  # raised once the chunks before it are taken
                    following, failed = None, exc
                if following is None:
                    more = False
                    break
                queue.append(_submit(pool, *following, channels, stacks.groups))
                offset = following[0].line_offset + following[1]
            for note in notes:  # this chunk's layout notes, then its parse's warnings
                _merge_note(warnings, note)
            chunk, parse_warnings = future.result()
            warnings.extend(parse_warnings)
            if chunk.table.num_columns or chunk.groups:
                lines.add(rows, text, chunk.num_rows, breaks)
                rows += chunk.num_rows
                tables.append(stacks.add(chunk))
            del chunk
            if max_rows is not None and rows > max_rows:
                for ahead in queue:
                    ahead[2].cancel()
                raise TooManySamples.rows(first.name, max_rows)
            del text, future
        if failed is not None:
            raise failed
    PARSE_POOL.release_unused()
    return tables, lines


#: Chunks parsed at once (each in its own helper thread, pyarrow single-threaded within it).
PARSE_AHEAD = 2

#: A chunk being parsed: its text, its line breaks, the parse's future (chunk, warnings) and
#: the chunk's layout notes.
_Pending = tuple[Text, int, "Future[tuple[Chunk, list[str]]]", list[str]]


def _submit(
    pool: ThreadPoolExecutor,
    text: Text,
    breaks: int,
    last: bool,
    notes: list[str],
    channels: dict[str, int],
    groups: list[tuple[str, ...]],
) -> _Pending:
    """Start parsing ``text`` in ``pool`` (the columns of each of ``groups`` as one array where
    the compiled parse reads it); its warnings are kept apart until it is taken."""

    def run() -> tuple[Chunk, list[str]]:
        own: list[str] = []
        chunk = parse_chunk(
            text, channels, None, own, last=last, chunked=True, groups=groups, breaks=breaks
        )
        return chunk, own

    return text, breaks, pool.submit(run), notes


def _next_text(
    first: Text, rest: Iterator[Piece], offset: int
) -> tuple[Text, int, bool, list[str]] | None:
    """The next chunk of ``rest`` as a :class:`Text` with the first chunk's header, numbered
    from line ``offset + 1``, its layout quirks evened out as :func:`locate` does for the
    first (looking only for the marks its census found): (text, its line breaks, is it the
    last, layout notes); None after the last."""
    step = next(rest, None)
    if step is None:
        return None
    chunk, breaks, last, marks = step
    data, notes = clean(chunk, marks)
    if last:
        data, more = trailing_notes(data, first.delimiter, 0)
        notes += more
    if data is not chunk:  # rewritten (CR-only line ends become LF, comments #): count again
        breaks = data.count(b"\n")
    known = marks if data is chunk else None
    text = replace(
        first, data=data, header_line=0, data_offset=0, line_offset=offset, notes=(), marks=known
    )
    return text, breaks, last, notes


def _merge_note(warnings: list[str], note: str) -> None:
    """Add a later chunk's layout note: a note already there is not repeated, and a counted one
    ("12 comment lines starting with % or // skipped") adds its count to the earlier one's."""
    count, _, rest = note.partition(" ")
    for i, seen in enumerate(warnings):
        before, _, tail = seen.partition(" ")
        if count.isdigit() and before.isdigit() and tail == rest:
            warnings[i] = f"{int(before) + int(count)} {rest}"
            return
        if seen == note:
            return
    warnings.append(note)


def _join(tables: list[pa.Table], text: Text) -> pa.Table:
    """The chunks' tables as one (their columns chunked, nothing copied); a time column read
    as integers in some chunks and as decimals in others is decimal throughout (text if any
    chunk read it as text)."""
    if not tables:
        raise no_data(text)
    if not tables[0].num_columns:  # every column went into the stacks
        tables.clear()
        return pa.table({})
    types = {name: {t.schema.field(name).type for t in tables} for name in tables[0].column_names}
    for name, kinds in types.items():
        if len(kinds) == 1:
            continue
        target = pa.string() if pa.string() in kinds else pa.float64()
        for i, t in enumerate(tables):
            index = t.schema.get_field_index(name)
            tables[i] = t.set_column(index, name, t.column(name).cast(target))
    joined = pa.concat_tables(tables)
    tables.clear()
    return joined


def _sniff(head: bytes, name: str) -> bool:
    """Never claims a file: text is what the loader reads when no other format does (``detect``
    returns None), so a more specific text format (phyphox, PX4 CSV) always wins."""
    return False


def read_file(
    path: Path, options: LoadOptions, reader: Callable[[bytes, str, LoadOptions], Any]
) -> ImuLog:
    """A text format's ``read``: the file's bytes (gunzipped) through ``reader`` (its
    ``read_bytes``), then the loader's shared last steps. It never calls ``load`` again, so a
    caller that dispatches on ``detect`` first cannot loop."""
    # lazy: the loader imports the format registry
    from imulab.io.loader import _decompress, _read_bytes, text_limit
    from imulab.io.normalize import finish

    raw, name = _read_bytes(path, options.filename)
    data = _decompress(raw, name, text_limit(options.max_rows))
    log: ImuLog = reader(data, name, options)[0]
    return finish(log, options.mapping)


def _read(path: Path, options: LoadOptions) -> ImuLog:
    return read_file(path, options, _read_bytes)


def _read_bytes(data: bytes, name: str, options: LoadOptions) -> tuple[ImuLog, float]:
    return read_text(data, name, options.mapping, options.max_rows)


CSV = register(
    LogFormat(
        name="csv",
        label="delimited text (CSV, TSV; plain or gzip)",
        suffixes=(),  # text: never claimed by name (the fallback), see _sniff
        sniff=_sniff,
        read=_read,
        extra={"text": True, "read_bytes": _read_bytes},
    )
)
