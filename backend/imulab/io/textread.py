"""Text logs: find the header, sniff the delimiter, parse the chosen columns with pyarrow.

:func:`locate` finds the header line (skipping ``#`` comment lines, but taking a ``#``-prefixed
header such as EuRoC's ``#timestamp [ns],w_RS_S_x [rad s^-1],...``) and sniffs the delimiter
(comma, semicolon, tab, pipe or whitespace; decimal commas with a semicolon or tab delimiter).
:func:`parse` reads only the columns the loader needs with pyarrow. Every message names the line
of the file (1-based).
"""

from __future__ import annotations

import codecs
import csv
import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from imulab.errors import InputError, TooManySamples
from imulab.io.numeric_csv import MARKS, Chunk, compiled_parse

# Strings pyarrow reads as null (NaN) in a float column.
_NULLS = ("", "nan", "NaN", "NAN", "-nan", "-NaN", "NA", "N/A", "n/a", "null", "NULL", "None")
_MAX_SNIFF_LINES = 1000
# A cell pyarrow reads as a float64 or as null (the error path finds the first that is not).
_NUMBER_RE = (
    r"^\s*(?:[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?i:inf|infinity|nan)"
    r"|NA|N/A|n/a|null|NULL|None|)\s*$"
)


@dataclass(frozen=True)
class Text:
    """The decompressed file and where its parts are."""

    data: bytes
    name: str
    header_line: int  # 1-based line number of the header
    data_offset: int  # byte offset of the first line after the header
    names: list[str]
    delimiter: str  # ",", ";", "\t" or " " (runs of whitespace)
    decimal_comma: bool
    unit_comments: dict[str, str]
    notes: tuple[str, ...] = ()  # what reading the layout did (comment styles, dropped rows)
    line_offset: int = 0  # lines of the file before ``data`` (a later chunk of a long file)
    row_lines: RowLines | None = None  # the file's line of every data row (chunked reads)
    rewritten: bool = False  # ``data`` is a table made from another layout (not the file's lines)
    marks: frozenset[bytes] | None = None  # which of numeric_csv.MARKS ``data`` holds, if known

    def holds(self, mark: bytes) -> bool:
        """Whether ``data`` holds the byte ``mark`` (:func:`holds`)."""
        return holds(self.data, self.marks, mark)


def holds(data: bytes, marks: frozenset[bytes] | None, mark: bytes) -> bool:
    """Whether ``data`` holds the byte ``mark``: from ``marks`` (its census:
    :func:`imulab.io.numeric_csv.census`) for one of MARKS when known, else by a scan."""
    if marks is None or mark not in MARKS:
        return mark in data
    return mark in marks


class RowLines:
    """The 1-based file line of each data row of a file read in chunks, kept compactly.

    A chunk whose data rows follow each other line by line (no blank or comment line among
    them) is two numbers; only a chunk with such lines keeps its rows' line numbers.
    """

    def __init__(self) -> None:
        self._starts: list[int] = []  # first data row of each chunk
        self._runs: list[int | np.ndarray] = []  # first line, or the line of every row

    def add(self, first_row: int, text: Text, rows: int, breaks: int) -> None:
        """The ``rows`` data rows of chunk ``text`` (which holds ``breaks`` line feeds), the
        first of them row ``first_row``."""
        data = text.data
        count = breaks + (0 if data.endswith(b"\n") or not data else 1)
        self._starts.append(first_row)
        if rows == count - text.header_line:  # one row a line: the first line says it all
            self._runs.append(text.line_offset + text.header_line + 1)
        else:
            self._runs.append(data_lines(text)[:rows])

    def add_run(self, first_row: int, first_line: int) -> None:
        """Data rows from ``first_row`` on, one a line from line ``first_line`` (rows that
        come without text: a table's)."""
        self._starts.append(first_row)
        self._runs.append(first_line)

    def line(self, row: int) -> int | None:
        """The line of data row ``row`` (from 0), or None beyond the rows added."""
        k = int(np.searchsorted(self._starts, row, side="right")) - 1
        if k < 0:
            return None
        run, local = self._runs[k], row - self._starts[k]
        if isinstance(run, int):
            return run + local
        return int(run[local]) if local < run.size else None


# -- header, delimiter ------------------------------------------------------------------------


def decode(line: bytes) -> str:
    try:
        return line.decode("utf-8")
    except UnicodeDecodeError:
        return line.decode("latin-1")


def split(line: str, delimiter: str) -> list[str]:
    if delimiter == " ":
        return line.split()
    try:
        return next(csv.reader([line], delimiter=delimiter, skipinitialspace=True), [])
    except csv.Error:  # a field beyond csv's limit (131072 characters): no log line
        limit = csv.field_size_limit()
        raise InputError(f"a field is longer than {limit} characters, the field limit") from None


def is_number(cell: str) -> bool:
    cell = cell.strip().strip('"')
    if cell in _NULLS:
        return True
    try:
        float(cell)
    except ValueError:
        return False
    return True


def cell_value(cell: str) -> float:
    """The number of a cell that :func:`is_number` accepts: quotes stripped, a null token NaN."""
    cell = cell.strip().strip('"')
    return math.nan if cell in _NULLS else float(cell)


def numeric_row(cells: list[str], decimal_comma: bool) -> bool:
    if decimal_comma:
        cells = [c.replace(",", ".") for c in cells]
    return bool(cells) and all(is_number(c) for c in cells)


def sniff(header: str, rows: list[str], strict: bool = False) -> tuple[str, bool]:
    """The delimiter giving the header and the sample rows one consistent field count.

    Without a consistent one, the delimiter that splits the header into most fields (so that the
    parser names the first line that does not fit), or "" when ``strict``.
    """
    for delimiter in (",", "\t", ";", "|", " "):
        fields = split(header, delimiter)
        if len(fields) < 2:
            continue
        if rows and not all(len(split(r, delimiter)) == len(fields) for r in rows):
            continue
        decimal_comma = delimiter != "," and any(re.search(r"\d,\d", r) for r in rows)
        return delimiter, decimal_comma
    if strict:
        return "", False
    counts = {d: len(split(header, d)) for d in (",", "\t", ";", "|")}
    best = max(counts, key=lambda d: counts[d])
    return (best, False) if counts[best] >= 2 else ("", False)


def unit_comment(line: str, into: dict[str, str]) -> None:
    m = re.match(r"#\s*units?\s*:\s*(.*)$", line, flags=re.IGNORECASE)
    if m:
        for item in re.split(r"[\s,;]+", m.group(1).strip()):
            key, _, value = item.partition("=")
            if key and value:
                into[key.strip().lower()] = value.strip()


#: Bytes that do not occur in text (C0 controls but tab, newline, vertical tab, form feed, CR).
_CONTROL_BYTES = bytes(b for b in range(32) if not 9 <= b <= 13)


def check_text(data: bytes, name: str) -> None:
    """InputError for binary data: a NUL byte, or mostly control bytes, in the first 64 KiB."""
    head = data[:65536]
    nul = head.find(b"\0")
    control = len(head) - len(head.translate(None, _CONTROL_BYTES))
    if head[:2] == b"\x1f\x8b":
        raise InputError(
            f"{name}: the decompressed content is gzip again (compressed twice); decompress it "
            "once (gunzip) and upload the result"
        )
    if nul >= 0 or control > 0.05 * len(head):
        where = f" (a NUL byte at offset {nul})" if nul >= 0 else ""
        raise InputError(
            f"{name}: this is binary data, not a text CSV{where}; export the log as CSV text"
        )


#: A quoted number with one decimal comma: "-12,5", "0,0012", "1,5e-3" (never a thousands
#: separator: those come in groups, "1,234,567", or not quoted).
_QUOTED_DECIMAL_COMMA = re.compile(rb'"([-+]?\d+),(\d+(?:[eE][-+]?\d+)?)"')


def clean(data: bytes, marks: frozenset[bytes] | None = None) -> tuple[bytes, list[str]]:
    """The text with its layout quirks evened out, line numbers kept, and notes on what changed.

    CR-only line endings (old Mac, some loggers) become LF; whitespace-only lines become empty
    lines; ``%`` (MATLAB / NXP loggers) and ``//`` comment lines become ``#`` comments. A ``%``
    line that is a header (``%time,field.header.seq,...`` from ``rostopic echo -p``) stays.
    Quoted numbers with a decimal comma (``"0,0012"``, a comma-decimal spreadsheet's CSV) get a
    decimal point and lose their quotes.
    ``marks``: which of numeric_csv.MARKS ``data`` holds (its census), else each is scanned for
    (each step only removes marks, so those of the text as given hold for the steps after it).
    """
    notes: list[str] = []
    head = data[:65536]
    if b"\r" in head and b"\n" not in head:
        data = data.replace(b"\r", b"\n")
        notes.append("CR-only line endings read as line breaks")
    # The regular expressions run only when their marks occur at all (a large clean file skips).
    # (one-byte checks first: memchr-fast, where a two-byte search costs 1 ms a MB)
    spaced = holds(data, marks, b" ") or holds(data, marks, b"\t")
    if (
        spaced
        and (b"\n " in data or b"\n\t" in data or data[:1] in b" \t")
        and re.search(rb"(?m)^[ \t]+\r?$", data)
    ):
        data = re.sub(rb"(?m)^[ \t]+(\r?)$", rb"\1", data)
    if holds(data, marks, b'"') and _QUOTED_DECIMAL_COMMA.search(data):
        count = len(_QUOTED_DECIMAL_COMMA.findall(data))
        data = _QUOTED_DECIMAL_COMMA.sub(rb"\1.\2", data)
        notes.append(
            f'{count} quoted numbers with a decimal comma ("0,0012", as a spreadsheet in a '
            "comma-decimal locale writes them) read with a decimal point"
        )
    pattern = rb"(?m)^[ \t]*(?:%|//)(?=[ \t]|\r?$|[^,;\t\r\n]*\r?$)"
    commented = holds(data, marks, b"%") or (holds(data, marks, b"/") and b"//" in data)
    if commented and re.search(pattern, data):
        count = len(re.findall(pattern, data))
        data = re.sub(pattern, b"#", data)
        notes.append(f"{count} comment lines starting with % or // skipped")
    return data, notes


def _sniff_lines(data: bytes) -> list[tuple[int, int, str]]:
    """(line number, offset of the next line, text) of the first lines."""
    lines: list[tuple[int, int, str]] = []
    offset = 0
    for number in range(1, _MAX_SNIFF_LINES + 1):
        end = data.find(b"\n", offset)
        stop = len(data) if end < 0 else end + 1
        lines.append((number, stop, decode(data[offset:stop]).rstrip("\r\n")))
        offset = stop
        if end < 0:
            break
    return lines


def locate(data: bytes, name: str, mapping: Mapping[str, Any] | None = None) -> Text:
    """Find the header (or name the columns of a headerless file) and the delimiter.

    ``mapping["columns"]`` names the columns of a file without a header (``"_"`` skips one);
    without it, a headerless file in a common app layout is recognized (:mod:`imulab.io.layouts`).
    """
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    elif data[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 ("Unicode text" from spreadsheets)
        try:
            data = data.decode("utf-16").encode("utf-8")
        except UnicodeDecodeError:
            raise InputError(f"{name}: starts like UTF-16 text but does not decode as it") from None
    if not data.strip():
        raise InputError(f"{name}: the file is empty")
    check_text(data, name)
    data, notes = clean(data)
    lines = _sniff_lines(data)
    units: dict[str, str] = {}
    comment: tuple[int, int, str] | None = None
    first = None
    for i, (_number, _stop, line) in enumerate(lines):
        if not line.strip():
            continue
        if line.lstrip().startswith("#"):
            unit_comment(line.strip(), units)
            comment = lines[i]
            continue
        first = i
        break
    if first is None:
        raise InputError(f"{name}: no header line (the file holds only comments)")
    number, stop, header = lines[first]
    samples = [ln for _, _, ln in lines[first + 1 : first + 21] if ln.strip() and ln[0] != "#"]
    columns = (mapping or {}).get("columns")
    if columns or looks_numeric(header):
        # EuRoC writes its header as a comment: "#timestamp [ns],w_RS_S_x [rad s^-1],...". Take
        # the last comment line when it splits like the data and is not numbers itself.
        rows = [header, *samples]
        if (
            not columns
            and comment is not None
            and not looks_numeric(comment[2].lstrip("# "))
            and sniff(comment[2].strip(), rows, strict=True)[0]
        ):
            samples = rows
            number, stop, header = comment
            header = header.lstrip()
        else:
            # lazy: layouts imports textread's splitting
            from imulab.io.layouts import android_table, headerless

            start = lines[first - 1][1] if first > 0 else 0
            table = None if columns else android_table(data[start:])
            if table is not None:
                found = locate(table[0], name)
                return replace(found, notes=(*notes, *table[1], *found.notes), rewritten=True)
            named = headerless(name, number, rows, columns)
            data, more = trailing_notes(data, named.delimiter, start)
            return Text(
                data,
                name,
                number - 1,
                start,
                named.names,
                named.delimiter,
                named.decimal_comma,
                units,
                (*notes, *named.notes, *more),
            )
    try:
        delimiter, decimal_comma = sniff(header, samples)
    except InputError as exc:  # a field beyond csv's limit: name the file and the line
        long = next((n for n, _, ln in lines if len(ln) > csv.field_size_limit()), number)
        raise InputError(f"{name}: line {long}: {exc}") from None
    if not delimiter and all(len(ln.split()) <= 1 for ln in [header, *samples]):
        raise InputError(
            f"{name}: found one column ({header.strip()[:40]!r}, line {number}); a log needs a "
            "time column t and the channels acc_x, acc_y, acc_z and/or gyr_x, gyr_y, gyr_z "
            "(mag_x, mag_y, mag_z optional), separated by commas"
        )
    if not delimiter:
        raise InputError(
            f"{name}: cannot tell the delimiter: line {number} and the lines after it do not split "
            "into the same number of fields with a comma, tab, semicolon, pipe or spaces"
        )
    names = [c.strip() for c in split(header, delimiter)]
    data, more = trailing_notes(data, delimiter, stop)
    return Text(data, name, number, stop, names, delimiter, decimal_comma, units, (*notes, *more))


def trailing_notes(
    data: bytes, delimiter: str, floor: int, most: int = 20
) -> tuple[bytes, list[str]]:
    """Turn note rows after the data into comments: rows of empty cells (``,,,,,,``) and rows
    with text in fewer than half their cells (``Step: 0.005 = 1/200,,,,,,``), as a spreadsheet
    saves them. At most
    ``most`` rows at the end, none before byte ``floor`` (the first data row); line numbers
    are kept."""
    end = len(data.rstrip(b"\r\n \t"))
    cut: list[tuple[int, str]] = []
    pos = end
    while len(cut) < most and pos > floor:
        start = data.rfind(b"\n", 0, pos) + 1
        if start < floor:
            break
        line = decode(data[start:pos]).strip("\r")
        if not line.strip() or line.lstrip().startswith("#"):
            pos = start - 1
            continue
        cells = [c.strip() for c in split(line, delimiter)]
        filled = [c for c in cells if c]
        if not filled or (
            len(filled) * 2 < len(cells) and not numeric_row(filled, delimiter in ";\t")
        ):
            cut.append((start, line))
            pos = start - 1
            continue
        break
    if not cut or pos <= floor:
        return data, []
    out = bytearray(data)
    for start, _ in sorted(cut, reverse=True):
        out[start:start] = b"#"
    example = next((ln for _, ln in cut if ln.strip(delimiter + " ")), cut[0][1])
    note = f"{len(cut)} note rows after the data ignored (e.g. {example[:40]!r})"
    return bytes(out), [note]


def looks_numeric(line: str) -> bool:
    for delimiter in (",", "\t", ";", "|", " "):
        cells = split(line, delimiter)
        if len(cells) >= 2:
            return numeric_row(cells, decimal_comma=delimiter in ";\t ")
    return is_number(line)


# -- parsing ----------------------------------------------------------------------------------


def body_of(text: Text) -> bytes | memoryview:
    """The data rows of ``text`` (after the header) as pyarrow reads them.

    A plain body (no comment line, comma or tab delimiter, decimal points) is a memoryview of
    ``text.data``: no copy of a text of hundreds of MB. Otherwise a rewritten copy (bytes).
    """
    start = text.data_offset
    data = text.data
    comments = text.holds(b"#") and (data.find(b"\n#", start) >= 0 or data.startswith(b"#", start))
    if not comments and text.delimiter != " " and not text.decimal_comma:
        return memoryview(data)[start:]
    body = data[start:]
    if comments:
        body = re.sub(rb"(?m)^[ \t]*#[^\n]*\n?", b"", body)
    if text.delimiter == " ":
        body = re.sub(rb"(?m)^[ \t]+|[ \t]+$", b"", body.replace(b"\r", b""))
        body = re.sub(rb"[ \t]+", b",", body)
    elif text.decimal_comma:
        body = body.replace(b",", b".")
    return body


def _blank(body: bytes | memoryview) -> bool:
    """True when ``body`` holds only whitespace (found without copying it)."""
    return re.search(rb"[^ \t\r\n\x0b\x0c]", body) is None


def _reader(body: bytes | memoryview) -> pa.BufferReader:
    """A zero-copy pyarrow stream over ``body``."""
    return pa.BufferReader(pa.py_buffer(body))


def data_lines(text: Text) -> np.ndarray:
    """1-based file line number of each data row (after the header, not blank nor a comment)."""
    buf = np.frombuffer(text.data, dtype=np.uint8)
    nl = np.flatnonzero(buf == 10)
    starts = np.concatenate(([0], nl + 1))
    ends = np.concatenate((nl, [buf.size]))
    keep = starts < buf.size
    starts, ends = starts[keep], ends[keep]
    numbers = np.arange(1, starts.size + 1)
    first = buf[np.minimum(starts, buf.size - 1)]
    length = ends - starts
    blank = (length == 0) | ((length == 1) & (first == 13))
    comment = first == ord("#")
    mask = (numbers > text.header_line) & ~blank & ~comment
    return numbers[mask] + text.line_offset


def line_of(text: Text, row: int) -> int:
    """The 1-based file line of data row ``row`` (from 0) of ``text``."""
    if text.row_lines is not None:
        found = text.row_lines.line(row)
        if found is not None:
            return found
    lines = data_lines(text)
    if 0 <= row < lines.size:
        return int(lines[row])
    return text.line_offset + text.header_line + 1 + row


def parse(
    text: Text,
    channels: dict[str, int],
    max_rows: int | None,
    warnings: list[str],
    *,
    last: bool = True,
) -> pa.Table:
    """The channels' columns of ``text``'s data rows (sensor columns float64): the table of
    :func:`parse_chunk` without groups."""
    return parse_chunk(text, channels, max_rows, warnings, last=last).table


def parse_chunk(
    text: Text,
    channels: dict[str, int],
    max_rows: int | None,
    warnings: list[str],
    *,
    last: bool = True,
    chunked: bool = False,
    groups: Sequence[tuple[str, ...]] = (),
    breaks: int | None = None,
) -> Chunk:
    """The channels' columns of ``text``'s data rows (sensor columns float64), those of each
    group in ``groups`` as one (rows, k) array when the compiled parse reads the text
    (:func:`~imulab.io.numeric_csv.compiled_parse`: plain decimals), else every column in the
    chunk's table (pyarrow's parse).

    ``chunked``: ``text`` is one of many chunks of a long file, parsed beside others: pyarrow
    parses it in this thread, and the pool's freed pages are left for the next chunk's parse
    (released once at the end of the file).

    ``last`` is False for a chunk of a long file that more chunks follow: its last row is then
    not the file's (an incomplete last row is dropped only at the end of the file), and a chunk
    without data rows is an empty table, not an error. ``breaks``: the line breaks of
    ``text.data``, when the caller has counted them.
    """
    body = body_of(text)
    if _blank(body):
        if not last or text.line_offset:
            return Chunk(pa.table({}), 0)
        raise no_data(text)
    if breaks is None:  # (a chunk of a long file comes counted)
        breaks = _count_lines(body)
    if max_rows is not None and breaks > 2 * max_rows + 1000:
        raise TooManySamples.rows(text.name, max_rows)
    names = unique(text.names)
    used = sorted(set(channels.values()))
    include = [names[i] for i in used]
    # Sensor columns are float64; the time column is left to inference (int64 keeps nanosecond
    # epochs exact) and read as text if a later block does not fit the inferred type.
    types = {names[i]: pa.float64() for i in used if i != channels.get("t")}
    if "movement" in channels:  # 0/1 or true/false
        types[names[channels["movement"]]] = pa.string()
    delimiter = "," if text.delimiter == " " else text.delimiter
    chunk = None
    if not text.holds(b'"'):  # (a quoted field may hold a delimiter: pyarrow's to read)
        flags = [names[channels["movement"]]] if "movement" in channels else []
        chunk = compiled_parse(
            body, delimiter, names, include, types, breaks, groups, flags, PARSE_POOL
        )
    if chunk is None:
        table = _parse_with_pyarrow(
            text, body, names, include, types, channels, warnings, last, chunked
        )
        chunk = Chunk(table, table.num_rows)
    if chunk.num_rows == 0 and not text.line_offset:
        raise no_data(text)
    if max_rows is not None and chunk.num_rows > max_rows:
        raise TooManySamples.rows(text.name, max_rows, chunk.num_rows)
    return chunk


def _parse_with_pyarrow(
    text: Text,
    body: bytes | memoryview,
    names: list[str],
    include: list[str],
    types: dict[str, pa.DataType],
    channels: dict[str, int],
    warnings: list[str],
    last: bool,
    chunked: bool,
) -> pa.Table:
    """pyarrow's parse of ``body``: a time column that does not fit its inferred type is read
    again as text; rows of another field count become a warning (an incomplete last row) or
    an InputError (:func:`report_bad_rows`)."""
    bad_rows: list[str] = []

    def read(column_types: dict[str, pa.DataType]) -> pa.Table:
        bad_rows.clear()
        return _read_csv(text, body, names, include, column_types, bad_rows, not chunked)

    try:
        table = read(types)
    except pa.ArrowInvalid:
        if "t" not in channels:
            raise text_error(text, body, names, include) from None
        try:
            table = read({**types, names[channels["t"]]: pa.string()})
        except pa.ArrowInvalid:
            raise text_error(text, body, names, include) from None
    if not chunked:  # hand the parse blocks' pages back (about 3x the table)
        PARSE_POOL.release_unused()
    if bad_rows:
        report_bad_rows(text, bad_rows, len(names), warnings, last)
    return table


def _read_csv(
    text: Text,
    body: bytes | memoryview,
    names: list[str],
    include: list[str],
    column_types: dict[str, pa.DataType],
    bad_rows: list[str],
    threads: bool = True,
) -> pa.Table:
    """pyarrow's parse of ``body``: the ``include`` columns with ``column_types``; rows with
    another field count are skipped and their text appended to ``bad_rows``. ``threads``:
    pyarrow's own threads (off for a chunk of a long file: chunks are parsed side by side)."""

    def on_invalid(row: Any) -> str:
        bad_rows.append(row.text)
        return "skip"

    # Without a quote character in the text, quoting needs no handling (the parse is 40 %
    # faster); memchr-fast to check.
    quote: str | bool = '"' if b'"' in text.data else False
    delimiter = "," if text.delimiter == " " else text.delimiter
    return pacsv.read_csv(
        _reader(body),
        memory_pool=PARSE_POOL,
        read_options=pacsv.ReadOptions(
            column_names=names, block_size=_BLOCK_BYTES, use_threads=threads
        ),
        parse_options=pacsv.ParseOptions(
            delimiter=delimiter, quote_char=quote, invalid_row_handler=on_invalid
        ),
        convert_options=pacsv.ConvertOptions(
            include_columns=include,
            column_types=column_types,
            null_values=list(_NULLS),
            strings_can_be_null=False,
        ),
    )


def _count_lines(body: bytes | memoryview) -> int:
    """Line breaks in ``body``, counted in 4 MiB steps (no copy of the whole body)."""
    view = memoryview(body)
    step = 1 << 22
    return sum(bytes(view[i : i + step]).count(b"\n") for i in range(0, len(view), step))


def no_data(text: Text) -> InputError:
    return InputError(f"{text.name}: the file has a header (line {text.header_line}) but no data")


def unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        k = seen.get(n, 0)
        out.append(n if k == 0 else f"{n}.{k}")
        seen[n] = k + 1
    return out


def report_bad_rows(
    text: Text, bad_rows: list[str], n_fields: int, warnings: list[str], last: bool = True
) -> None:
    """Warn of an incomplete last row of the file (dropped); InputError for any other row whose
    field count differs from the header's."""
    lines = data_lines(text)
    delimiter = text.delimiter
    all_lines = text.data.split(b"\n")
    counts = []
    for i, number in enumerate(lines):
        line = decode(all_lines[int(number) - 1 - text.line_offset].rstrip(b"\r"))
        fields = len(split(line, delimiter))
        if fields != n_fields:
            counts.append((i, int(number), fields))
            if len(counts) == len(bad_rows):
                break
    if not counts:  # pragma: no cover - pyarrow and the scan disagree on a row
        raise InputError(f"{text.name}: {len(bad_rows)} rows do not have {n_fields} fields")
    row, number, fields = counts[0]
    last_row = lines.size - 1
    if len(counts) == 1 and row == last_row and last:
        warnings.append(
            f"dropped the incomplete last row (line {number}: {fields} of {n_fields} fields)"
        )
        return
    hint = " (decimal commas with a comma delimiter?)" if fields > n_fields else ""
    raise InputError(
        f"{text.name}: line {number} has {fields} fields but the header has {n_fields}{hint}"
    )


_BLOCK_BYTES = 1 << 22  # pyarrow's parse block: the longest line it can read


#: jemalloc's delay before freed pages go back to the system (ms). Long enough that a long
#: file's chunk parses (~30 ms each) reuse the pages the previous chunk freed (0 faulted every
#: chunk's pages in afresh: 367k page faults for 5 M rows against 157k, 1.4 s more system
#: time on the 2-core VM), short enough that a dropped column leaves the resident memory at
#: once; the loader releases explicitly where a large column goes.
PARSE_DECAY_MS = 100


def _parse_pool() -> pa.MemoryPool:
    """The pool parsed columns live in: jemalloc returning freed pages after PARSE_DECAY_MS,
    where pyarrow has it, so a column dropped once converted leaves the resident memory too
    (mimalloc, pyarrow's default, keeps freed pages in per-thread heaps that a release from
    another thread does not reach); else the default pool."""
    try:
        pool = pa.jemalloc_memory_pool()
        pa.jemalloc_set_decay_ms(PARSE_DECAY_MS)
    except (NotImplementedError, pa.ArrowNotImplementedError):
        return pa.default_memory_pool()
    return pool


PARSE_POOL = _parse_pool()


def _first_long_line(text: Text, limit: int) -> int:
    """1-based number of the file's first line longer than ``limit`` bytes (else the first
    data line)."""
    buf = np.frombuffer(text.data, dtype=np.uint8)
    ends = np.concatenate((np.flatnonzero(buf == 10), [buf.size]))
    starts = np.concatenate(([0], ends[:-1] + 1))
    long = np.flatnonzero(ends - starts > limit)
    first = int(long[0]) + 1 if long.size else text.header_line + 1
    return first + text.line_offset


def _not_text(text: Text) -> InputError | None:
    """The InputError naming the first data line of ``text`` with bytes that are not UTF-8 (a
    corrupted card or a binary file: pyarrow reads such a cell as no number and no string, and
    cannot show such a row), or None when all its data rows are UTF-8."""
    data = text.data
    try:
        codecs.decode(memoryview(data)[text.data_offset :], "utf-8")
    except UnicodeDecodeError as exc:
        at = text.data_offset + exc.start
        start = data.rfind(b"\n", 0, at) + 1
        line = data.count(b"\n", 0, at) + 1 + text.line_offset
        return InputError(
            f"{text.name}: line {line} holds bytes that are not text (0x{data[at]:02x} at "
            f"character {at - start + 1}): a corrupted or binary file? (a log's rows are text: "
            "numbers and delimiters)"
        )
    return None


def text_error(
    text: Text, body: bytes | memoryview, names: list[str], include: list[str]
) -> InputError:
    """The first cell of a numeric column that is not a number, as an InputError."""
    delimiter = "," if text.delimiter == " " else text.delimiter
    try:
        table = pacsv.read_csv(
            _reader(body),
            read_options=pacsv.ReadOptions(column_names=names, block_size=_BLOCK_BYTES),
            parse_options=pacsv.ParseOptions(
                delimiter=delimiter, invalid_row_handler=lambda row: "skip"
            ),
            convert_options=pacsv.ConvertOptions(
                include_columns=include, column_types=dict.fromkeys(include, pa.string())
            ),
        )
    except pa.ArrowInvalid as exc:  # bytes that are not UTF-8, or a row longer than a block
        if "straddl" in str(exc):  # pyarrow: a row longer than a parse block
            return InputError(
                f"{text.name}: line {_first_long_line(text, _BLOCK_BYTES)} is longer than "
                f"{_BLOCK_BYTES >> 20} MiB, the line length limit (a log line holds a few numbers)"
            )
        return _not_text(text) or InputError(
            f"{text.name}: cannot be parsed as CSV ({str(exc).splitlines()[0]})"
        )
    best: tuple[int, str, str] | None = None
    for column in include:
        ok = pc.match_substring_regex(table.column(column), _NUMBER_RE)
        first = pc.index(ok, False).as_py()
        if first < 0 or (best is not None and first >= best[0]):
            continue
        cell = str(table.column(column)[first].as_py()).strip()
        if not is_number(cell):
            best = (first, column, cell)
    if best is None:  # pragma: no cover
        return InputError(f"{text.name}: a numeric column holds text")
    row, column, cell = best
    return InputError(
        f"{text.name}: column {column!r} holds text {cell[:40]!r} at line {line_of(text, row)}"
    )
