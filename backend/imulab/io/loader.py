"""Read IMU logs (CSV, CSV.gz, zip) written by imulab or by other tools into an :class:`ImuLog`.

The reader finds the header (skipping ``#`` comment lines, but taking a ``#``-prefixed header such
as EuRoC's ``#timestamp [ns],w_RS_S_x [rad s^-1],...``), sniffs the delimiter (comma, semicolon,
tab or whitespace; decimal commas with a semicolon or tab delimiter), maps columns to channels from
their names (:mod:`imulab.io.columns`), parses only those columns with pyarrow, converts the units
the header names to SI (time s, acc m/s^2, gyr rad/s, mag uT), rebases time to 0 and checks the
result. Every problem a user can cause raises :class:`imulab.errors.InputError` with one line
naming the column, the line of the file (1-based) or the limit.
"""

from __future__ import annotations

import csv
import io
import math
import re
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO, Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.csv as pacsv

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.columns import UNIT_SCALE, detect_columns, header_unit, normalize_unit
from imulab.io.formats import LoadOptions
from imulab.io.formats.source import claimed_path

#: Fewest samples a log may have.
MIN_SAMPLES = 10
#: Largest deviation of |q| from 1 accepted (then rows are renormalized).
QUAT_NORM_TOL = 1e-2
#: Largest decompressed text accepted (bytes); with ``max_rows``, 2 KiB a row at most (this
#: bounds a gzip or zip bomb).
MAX_TEXT_BYTES = 4 << 30
#: Longest line accepted (bytes): a header of 200 000 columns fits, a one-line bomb does not.
MAX_LINE_BYTES = 16 << 20
#: Most bytes one decompression step produces (the bomb check runs between steps).
DECOMPRESS_STEP = 1 << 20
#: Jitter (std of dt / median dt) above which the loader says so in the warnings.
JITTER_NOTE = 1e-3

_SENSORS = ("acc", "gyr", "mag")
_AXES = ("x", "y", "z")
_Q_KEYS = ("qw", "qx", "qy", "qz")
_CHANNEL_KEYS = (
    "t",
    *(f"{s}_{a}" for s in _SENSORS for a in _AXES),
    *_Q_KEYS,
    "movement",
)
# Strings pyarrow reads as null (NaN) in a float column.
_NULLS = ("", "nan", "NaN", "NAN", "-nan", "-NaN", "NA", "N/A", "n/a", "null", "NULL", "None")
_MAX_SNIFF_LINES = 1000
# A cell pyarrow reads as a float64 or as null (the error path finds the first that is not).
_NUMBER_RE = (
    r"^\s*(?:[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?|[-+]?(?i:inf|infinity|nan)"
    r"|NA|N/A|n/a|null|NULL|None|)\s*$"
)

Source = str | Path | bytes | bytearray | memoryview | IO[bytes]


@dataclass(frozen=True)
class _Text:
    """The decompressed file and where its parts are."""

    data: bytes
    name: str
    header_line: int  # 1-based line number of the header
    data_offset: int  # byte offset of the first line after the header
    names: list[str]
    delimiter: str  # ",", ";", "\t" or " " (runs of whitespace)
    decimal_comma: bool
    unit_comments: dict[str, str]


def load(
    path_or_buffer: Source,
    mapping: Mapping[str, Any] | None = None,
    filename: str | None = None,
    max_rows: int | None = None,
    max_bytes: int | None = None,
    *,
    topics: Sequence[str] = (),
) -> ImuLog:
    """Read a CSV, gzip-compressed CSV or zipped IMU log, or a log a registered format claims.

    A zip holds one log, or is a Sensor Logger export whose per-sensor files are merged on one
    time base (:mod:`imulab.io.archive`).

    Parameters
    ----------
    path_or_buffer:
        A path (str or Path), the file's bytes, or a binary file object. Gzip is recognized by its
        magic bytes, whatever the name.
    mapping:
        Optional explicit column mapping that overrides detection, e.g. ``{"t": "time",
        "acc_x": "ax", ..., "units": {"t": "ms", "acc": "g", "gyr": "deg/s", "mag": "uT"}}``.
        Keys are ``t``, ``acc_x``..``mag_z``, ``qw``..``qz`` and ``movement``; a value of None drops
        that channel (naming one axis of a sensor drops the sensor). ``"rate": hz`` synthesizes
        ``t = i / rate`` for a file without a time column.
    filename:
        Name used in messages and for hints (``Accelerometer.csv``) when a buffer is given.
    max_rows:
        Largest number of data rows accepted (InputError with status 413 beyond it).
    max_bytes:
        Largest decompressed size in bytes, over every layer of a gzip / zip (default
        :func:`text_limit` of ``max_rows``; InputError 413 beyond it).
    topics:
        Topics (ROS bags) or message names (PX4 ULog) to read; empty chooses by default.

    Returns
    -------
    ImuLog
        t (n,) in s from 0; acc (n, 3) m/s^2; gyr (n, 3) rad/s; mag (n, 3) uT when the unit is
        known (``units["mag"]`` is then the source unit), else as-is with ``units["mag"] ==
        "unknown"``; q_ref (n, 4) wxyz with NaN rows where missing; movement (n,) bool; rate =
        1 / median dt in Hz. ``units`` holds the source units, ``mapping`` the source column of
        each channel, ``warnings`` the conversions, timestamp jitter and dropped rows.

    Raises
    ------
    InputError
        Unreadable gzip, empty file, no data rows, no recognizable columns, text or NaN in a sensor
        column, fewer than ``MIN_SAMPLES`` samples, non-increasing time, a non-unit quaternion.
    """
    # -- robotics (issue 12): a file a registered format claims (ROS bag, MCAP, ULog) ---------
    with claimed_path(path_or_buffer, filename) as claim:
        if claim is not None:
            fmt, path = claim
            options = LoadOptions(mapping, tuple(topics), max_rows, filename or path.name)
            return fmt.read(path, options)
    # -- end robotics ----------------------------------------------------------------------
    raw, name = _read_bytes(path_or_buffer, filename)
    budget = Budget(text_limit(max_rows) if max_bytes is None else max_bytes)
    data = _decompress(raw, name, budget)
    if data[:4] == b"PK\x03\x04":
        from imulab.io.archive import load_zip

        return load_zip(data, name, mapping, max_rows, budget)
    if data is raw:  # plain text: the same budget and line limit as decompressed text
        budget.charge(len(data), name)
        check_line_lengths(data, name)
    return load_text(data, name, mapping, max_rows)[0]


def text_limit(max_rows: int | None) -> int:
    """Largest decompressed text accepted (bytes) for a row limit."""
    return MAX_TEXT_BYTES if max_rows is None else min(MAX_TEXT_BYTES, 2048 * max_rows + 65536)


def load_text(
    data: bytes,
    name: str,
    mapping: Mapping[str, Any] | None = None,
    max_rows: int | None = None,
) -> tuple[ImuLog, float]:
    """Parse decompressed CSV ``data``; returns the log and its first timestamp in s as written.

    The first timestamp (``nan`` when the time was synthesized from a rate) lets per-sensor files
    be put on one time base (:mod:`imulab.io.archive`).
    """
    text = _locate(cr_to_lf(data), name)
    warnings: list[str] = []
    if text.decimal_comma:
        warnings.append("decimal commas read as decimal points")
    channels, units = _choose_columns(text, mapping, warnings)
    table = _parse(text, channels, max_rows, warnings)
    return _build(text, table, channels, units, mapping, warnings)


# -- bytes ------------------------------------------------------------------------------------


def _read_bytes(source: Source, filename: str | None) -> tuple[bytes, str]:
    if isinstance(source, (str, Path)):
        path = Path(source)
        try:
            return path.read_bytes(), filename or path.name
        except FileNotFoundError:
            raise InputError(f"{path}: no such file", status_code=404) from None
        except IsADirectoryError:
            raise InputError(f"{path}: is a directory, not a log file") from None
        except OSError as exc:
            raise InputError(f"{path}: cannot be read ({exc.strerror})") from None
    if isinstance(source, (bytes, bytearray, memoryview)):
        return bytes(source), filename or "<bytes>"
    read = getattr(source, "read", None)
    if read is None:
        raise InputError(f"cannot read a log from a {type(source).__name__}")
    content = read()
    if isinstance(content, str):
        content = content.encode("utf-8")
    name = filename or str(getattr(source, "name", "") or "<buffer>")
    return bytes(content), Path(name).name if name and not name.startswith("<") else name


class Budget:
    """How many decompressed bytes are left for one upload, over every layer of it.

    A gzip inside a zip inside a gzip draws on one budget: each layer's output is charged, so
    the whole file can never expand past the limit it started with (bytes).
    """

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.left = limit

    def charge(self, n: int, name: str) -> None:
        """Take ``n`` bytes; InputError 413 once more than ``limit`` bytes were taken."""
        self.left -= n
        if self.left < 0:
            raise InputError(
                f"{name}: decompresses to more than {self.limit} bytes (the limit)",
                status_code=413,
            )


class _LineGuard:
    """Refuses a line longer than ``MAX_LINE_BYTES`` while the text is produced chunk by chunk
    (a one-line file would otherwise be decompressed in full and then scanned for a header)."""

    def __init__(self, name: str) -> None:
        self.name = name
        self.run = 0  # bytes since the last line break

    def feed(self, chunk: bytes | memoryview) -> None:
        chunk = bytes(chunk) if isinstance(chunk, memoryview) else chunk
        first = _first_break(chunk)
        if first < 0:
            self.run += len(chunk)
        else:
            self.run += first
            self._check()
            self.run = len(chunk) - 1 - max(chunk.rfind(b"\n"), chunk.rfind(b"\r"))
        self._check()

    def _check(self) -> None:
        if self.run > MAX_LINE_BYTES:
            raise InputError(
                f"{self.name}: a line longer than {MAX_LINE_BYTES >> 20} MiB; "
                "no IMU log has lines this long (is it one line without line breaks?)",
                status_code=413,
            )


def _first_break(chunk: bytes) -> int:
    hits = [i for i in (chunk.find(b"\n"), chunk.find(b"\r")) if i >= 0]
    return min(hits) if hits else -1


def cr_to_lf(data: bytes) -> bytes:
    """Old Mac line ends (CR only, no LF anywhere in the first 64 KiB) turned into LF."""
    head = data[:65536]
    if b"\n" in head or b"\r" not in head:
        return data
    return data.replace(b"\r", b"\n")


def check_line_lengths(data: bytes, name: str) -> None:
    """InputError 413 when ``data`` holds a line longer than ``MAX_LINE_BYTES`` (checked in
    steps of ``DECOMPRESS_STEP`` bytes: memchr-fast, no copy of the whole text)."""
    guard = _LineGuard(name)
    view = memoryview(data)
    for start in range(0, len(data), DECOMPRESS_STEP):
        guard.feed(view[start : start + DECOMPRESS_STEP])


def _decompress(raw: bytes, name: str, limit: int | Budget) -> bytes:
    """Gunzip ``raw`` (every member) when it starts with the gzip magic, refusing > limit bytes.

    The output is produced in steps of at most ``DECOMPRESS_STEP`` bytes
    (``zlib.decompressobj().decompress(data, max_length)``), each charged to the budget and
    scanned for line breaks, so a bomb stops at the limit, and a one-line file at
    ``MAX_LINE_BYTES``, without ever holding more than the limit. ``limit`` is a byte count or
    the :class:`Budget` shared with the outer layers of the file.
    """
    budget = limit if isinstance(limit, Budget) else Budget(limit)
    if raw[:2] != b"\x1f\x8b":
        if name.lower().endswith(".gz"):
            raise InputError(f"{name}: the name ends in .gz but the content is not gzip")
        return raw
    out: list[bytes] = []
    guard = _LineGuard(name)
    data = raw
    try:
        while data[:2] == b"\x1f\x8b":
            d = zlib.decompressobj(wbits=31)
            while True:
                chunk = d.decompress(data, DECOMPRESS_STEP)
                budget.charge(len(chunk), name)
                guard.feed(chunk)
                out.append(chunk)
                if d.eof or not d.unconsumed_tail:
                    break
                data = d.unconsumed_tail
            if not d.eof:
                raise EOFError
            data = d.unused_data
    except (EOFError, zlib.error) as exc:
        reason = "truncated" if isinstance(exc, EOFError) else f"corrupt ({exc})"
        raise InputError(f"{name}: gzip data is {reason}") from None
    return b"".join(out)


# -- header, delimiter ------------------------------------------------------------------------


def _decode(line: bytes) -> str:
    try:
        return line.decode("utf-8")
    except UnicodeDecodeError:
        return line.decode("latin-1")


def _split(line: str, delimiter: str) -> list[str]:
    if delimiter == " ":
        return line.split()
    try:
        return next(csv.reader([line], delimiter=delimiter, skipinitialspace=True), [])
    except csv.Error:  # a field beyond csv's limit (131072 characters): no log line
        limit = csv.field_size_limit()
        raise InputError(f"a field is longer than {limit} characters, the field limit") from None


def _is_number(cell: str) -> bool:
    cell = cell.strip().strip('"')
    if cell in _NULLS:
        return True
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _numeric_row(cells: list[str], decimal_comma: bool) -> bool:
    if decimal_comma:
        cells = [c.replace(",", ".") for c in cells]
    return bool(cells) and all(_is_number(c) for c in cells)


def _sniff(header: str, rows: list[str], strict: bool = False) -> tuple[str, bool]:
    """The delimiter giving the header and the sample rows one consistent field count.

    Without a consistent one, the delimiter that splits the header into most fields (so that the
    parser names the first line that does not fit), or "" when ``strict``.
    """
    for delimiter in (",", "\t", ";", "|", " "):
        fields = _split(header, delimiter)
        if len(fields) < 2:
            continue
        if rows and not all(len(_split(r, delimiter)) == len(fields) for r in rows):
            continue
        decimal_comma = delimiter != "," and any(re.search(r"\d,\d", r) for r in rows)
        return delimiter, decimal_comma
    if strict:
        return "", False
    counts = {d: len(_split(header, d)) for d in (",", "\t", ";", "|")}
    best = max(counts, key=lambda d: counts[d])
    return (best, False) if counts[best] >= 2 else ("", False)


def _unit_comment(line: str, into: dict[str, str]) -> None:
    m = re.match(r"#\s*units?\s*:\s*(.*)$", line, flags=re.IGNORECASE)
    if m:
        for item in re.split(r"[\s,;]+", m.group(1).strip()):
            key, _, value = item.partition("=")
            if key and value:
                into[key.strip().lower()] = value.strip()


#: Bytes that do not occur in text (C0 controls but tab, newline, vertical tab, form feed, CR).
_CONTROL_BYTES = bytes(b for b in range(32) if not 9 <= b <= 13)


def _check_text(data: bytes, name: str) -> None:
    """InputError for binary data: a NUL byte, or mostly control bytes, in the first 64 KiB."""
    head = data[:65536]
    nul = head.find(b"\0")
    control = len(head) - len(head.translate(None, _CONTROL_BYTES))
    if nul >= 0 or control > 0.05 * len(head):
        where = f" (a NUL byte at offset {nul})" if nul >= 0 else ""
        raise InputError(
            f"{name}: this is binary data, not a text CSV{where}; export the log as CSV text"
        )


def _locate(data: bytes, name: str) -> _Text:
    if data.startswith(b"\xef\xbb\xbf"):
        data = data[3:]
    elif data[:2] in (b"\xff\xfe", b"\xfe\xff"):  # UTF-16 ("Unicode text" from spreadsheets)
        try:
            data = data.decode("utf-16").encode("utf-8")
        except UnicodeDecodeError:
            raise InputError(f"{name}: starts like UTF-16 text but does not decode as it") from None
    if not data.strip():
        raise InputError(f"{name}: the file is empty")
    _check_text(data, name)
    lines: list[tuple[int, int, str]] = []  # (line number, offset of next line, text)
    offset = 0
    for number in range(1, _MAX_SNIFF_LINES + 1):
        end = data.find(b"\n", offset)
        stop = len(data) if end < 0 else end + 1
        lines.append((number, stop, _decode(data[offset:stop]).rstrip("\r\n")))
        offset = stop
        if end < 0:
            break
    units: dict[str, str] = {}
    comment: tuple[int, int, str] | None = None
    first = None
    for i, (_number, _stop, line) in enumerate(lines):
        if not line.strip():
            continue
        if line.lstrip().startswith("#"):
            _unit_comment(line.strip(), units)
            comment = lines[i]
            continue
        first = i
        break
    if first is None:
        raise InputError(f"{name}: no header line (the file holds only comments)")
    number, stop, header = lines[first]
    samples = [ln for _, _, ln in lines[first + 1 : first + 21] if ln.strip() and ln[0] != "#"]
    if _looks_numeric(header):
        # EuRoC writes its header as a comment: "#timestamp [ns],w_RS_S_x [rad s^-1],...". Take
        # the last comment line when it splits like the data and is not numbers itself.
        rows = [header, *samples]
        if (
            comment is not None
            and not _looks_numeric(comment[2].lstrip("# "))
            and _sniff(comment[2].strip(), rows, strict=True)[0]
        ):
            samples = rows
            number, stop, header = comment
            header = header.lstrip()
        else:
            raise InputError(f"{name}: no header line: line {number} is data, not column names")
    try:
        delimiter, decimal_comma = _sniff(header, samples)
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
    names = [c.strip() for c in _split(header, delimiter)]
    return _Text(data, name, number, stop, names, delimiter, decimal_comma, units)


def _looks_numeric(line: str) -> bool:
    for delimiter in (",", "\t", ";", "|", " "):
        cells = _split(line, delimiter)
        if len(cells) >= 2:
            return _numeric_row(cells, decimal_comma=delimiter in ";\t ")
    return _is_number(line)


# -- columns ----------------------------------------------------------------------------------


def _choose_columns(
    text: _Text, mapping: Mapping[str, Any] | None, warnings: list[str]
) -> tuple[dict[str, int], dict[str, str | None]]:
    """Channel key -> column index, and group -> unit as the source gives it."""
    detection = detect_columns(text.names, text.name)
    channels = dict(detection.channels)
    channel_units: dict[str, str | None] = dict(detection.channel_units)
    mapping = dict(mapping or {})
    unit_override = mapping.pop("units", None) or {}
    mapping.pop("rate", None)
    for key, column in mapping.items():
        if key not in _CHANNEL_KEYS:
            known = ", ".join(_CHANNEL_KEYS)
            raise InputError(f"mapping: unknown channel {key!r}; use one of {known}")
        if column is None:
            _drop_channel(channels, key)
            continue
        if isinstance(column, int) and 0 <= column < len(text.names):
            index = column
        elif isinstance(column, str) and column in text.names:
            index = text.names.index(column)
        else:
            raise InputError(
                f"mapping: column {column!r} for {key} is not in {text.name} "
                f"(columns: {', '.join(text.names)})"
            )
        channels[key] = index
        group = "t" if key == "t" else key.split("_")[0]
        channel_units[key] = header_unit(group, text.names[index]) if group in UNIT_SCALE else None
    if detection.ignored and not mapping:
        warnings.append("ignored duplicate columns: " + ", ".join(detection.ignored))
    _check_triads(channels, text)
    if not any(f"{s}_x" in channels for s in _SENSORS):
        found = ", ".join(repr(n[:40]) for n in text.names[:12])
        if len(text.names) > 12:
            found += f", ... ({len(text.names)} columns)"
        raise InputError(
            f"{text.name}: no accelerometer, gyroscope or magnetometer columns recognized "
            f"(found {found}); name them like acc_x, gyr_x, mag_x or pass a mapping"
        )
    units: dict[str, str | None] = {}
    for group in ("t", *_SENSORS):
        keys = ["t"] if group == "t" else [f"{group}_{a}" for a in _AXES]
        given = {u for k in keys if k in channels and (u := channel_units.get(k)) is not None}
        if len(given) > 1:
            raise InputError(
                f"{text.name}: the {group} columns disagree on their unit: {sorted(given)}"
            )
        units[group] = given.pop() if given else None
    for group in ("t", *_SENSORS):  # "# units: mag=uT" as write_csv puts it
        comment = text.unit_comments.get(group)
        if comment is not None and units[group] is None:
            canonical = normalize_unit(group, comment)
            if canonical is None and not (group == "mag" and comment == "unknown"):
                raise InputError(f"{text.name}: unit comment {group}={comment!r} is not known")
            units[group] = canonical or "unknown"
    for group, value in dict(unit_override).items():
        if group not in UNIT_SCALE:
            raise InputError(f"mapping: units for unknown group {group!r}; use t, acc, gyr or mag")
        canonical = normalize_unit(group, str(value))
        if canonical is None and not (group == "mag" and value == "unknown"):
            known = ", ".join(UNIT_SCALE[group])
            raise InputError(f"mapping: unit {value!r} for {group} is not one of {known}")
        if units[group] not in (None, "unknown", canonical) and group in channel_units_given(
            channel_units
        ):
            raise InputError(
                f"mapping: unit {value!r} for {group} contradicts the header, which says "
                f"{units[group]!r}; rename the column if the header is wrong"
            )
        units[group] = canonical or "unknown"
    return channels, units


def channel_units_given(channel_units: Mapping[str, str | None]) -> set[str]:
    """The groups (t, acc, gyr, mag) whose unit a column header states."""
    return {"t" if k == "t" else k.split("_")[0] for k, u in channel_units.items() if u}


def _drop_channel(channels: dict[str, int], key: str) -> None:
    group = key.split("_")[0] if "_" in key else ("q" if key in _Q_KEYS else key)
    if group in _SENSORS:
        for axis in _AXES:
            channels.pop(f"{group}_{axis}", None)
    elif group == "q":
        for k in _Q_KEYS:
            channels.pop(k, None)
    else:
        channels.pop(key, None)


def _check_triads(channels: dict[str, int], text: _Text) -> None:
    for group in _SENSORS:
        have = [a for a in _AXES if f"{group}_{a}" in channels]
        if have and len(have) < 3:
            missing = [a for a in _AXES if a not in have]
            raise InputError(
                f"{text.name}: {group} has axes {', '.join(have)} "
                f"but no {', '.join(missing)} column"
            )
    have_q = [k for k in _Q_KEYS if k in channels]
    if have_q and len(have_q) < 4:
        missing = [k for k in _Q_KEYS if k not in have_q]
        raise InputError(
            f"{text.name}: quaternion columns {', '.join(have_q)} found but no {', '.join(missing)}"
        )


# -- parsing ----------------------------------------------------------------------------------


def _body(text: _Text) -> bytes:
    body = text.data[text.data_offset :]
    if b"\n#" in body or body.startswith(b"#"):
        body = re.sub(rb"(?m)^[ \t]*#[^\n]*\n?", b"", body)
    if text.delimiter == " ":
        body = re.sub(rb"(?m)^[ \t]+|[ \t]+$", b"", body.replace(b"\r", b""))
        body = re.sub(rb"[ \t]+", b",", body)
    elif text.decimal_comma:
        body = body.replace(b",", b".")
    return body


def _data_lines(text: _Text) -> np.ndarray:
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
    return numbers[mask]


def _line_of(text: _Text, row: int) -> int:
    lines = _data_lines(text)
    return int(lines[row]) if 0 <= row < lines.size else text.header_line + 1 + row


def _parse(
    text: _Text, channels: dict[str, int], max_rows: int | None, warnings: list[str]
) -> pa.Table:
    body = _body(text)
    if not body.strip():
        raise _no_data(text)
    if max_rows is not None and body.count(b"\n") > 2 * max_rows + 1000:
        raise InputError(f"{text.name}: more than {max_rows} rows (the limit)", status_code=413)
    names = _unique(text.names)
    used = sorted(set(channels.values()))
    include = [names[i] for i in used]
    # Sensor columns are float64; the time column is left to inference (int64 keeps nanosecond
    # epochs exact) and read as text if a later block does not fit the inferred type.
    types = {names[i]: pa.float64() for i in used if i != channels.get("t")}
    if "movement" in channels:  # 0/1 or true/false
        types[names[channels["movement"]]] = pa.string()
    bad_rows: list[str] = []

    def on_invalid(row: Any) -> str:
        bad_rows.append(row.text)
        return "skip"

    def read(column_types: dict[str, pa.DataType]) -> pa.Table:
        bad_rows.clear()
        return pacsv.read_csv(
            io.BytesIO(body),
            read_options=pacsv.ReadOptions(column_names=names, block_size=_BLOCK_BYTES),
            parse_options=pacsv.ParseOptions(delimiter=delimiter, invalid_row_handler=on_invalid),
            convert_options=pacsv.ConvertOptions(
                include_columns=include,
                column_types=column_types,
                null_values=list(_NULLS),
                strings_can_be_null=False,
            ),
        )

    delimiter = "," if text.delimiter == " " else text.delimiter
    try:
        table = read(types)
    except pa.ArrowInvalid:
        if "t" not in channels:
            raise _text_error(text, body, names, include) from None
        try:
            table = read({**types, names[channels["t"]]: pa.string()})
        except pa.ArrowInvalid:
            raise _text_error(text, body, names, include) from None
    if bad_rows:
        _report_bad_rows(text, bad_rows, len(names), table.num_rows, warnings)
    if table.num_rows == 0:
        raise _no_data(text)
    if max_rows is not None and table.num_rows > max_rows:
        raise InputError(
            f"{text.name}: {table.num_rows} rows, more than the limit of {max_rows}",
            status_code=413,
        )
    return table


def _no_data(text: _Text) -> InputError:
    return InputError(f"{text.name}: the file has a header (line {text.header_line}) but no data")


def _unique(names: list[str]) -> list[str]:
    seen: dict[str, int] = {}
    out = []
    for n in names:
        k = seen.get(n, 0)
        out.append(n if k == 0 else f"{n}.{k}")
        seen[n] = k + 1
    return out


def _report_bad_rows(
    text: _Text, bad_rows: list[str], n_fields: int, n_good: int, warnings: list[str]
) -> None:
    lines = _data_lines(text)
    delimiter = text.delimiter
    all_lines = text.data.split(b"\n")
    counts = []
    for i, number in enumerate(lines):
        line = _decode(all_lines[int(number) - 1].rstrip(b"\r"))
        fields = len(_split(line, delimiter))
        if fields != n_fields:
            counts.append((i, int(number), fields))
            if len(counts) == len(bad_rows):
                break
    if not counts:  # pragma: no cover - pyarrow and the scan disagree on a row
        raise InputError(f"{text.name}: {len(bad_rows)} rows do not have {n_fields} fields")
    row, number, fields = counts[0]
    last_row = lines.size - 1
    if len(counts) == 1 and row == last_row:
        warnings.append(
            f"dropped the incomplete last row (line {number}: {fields} of {n_fields} fields)"
        )
        return
    hint = " (decimal commas with a comma delimiter?)" if fields > n_fields else ""
    raise InputError(
        f"{text.name}: line {number} has {fields} fields but the header has {n_fields}{hint}"
    )


_BLOCK_BYTES = 1 << 22  # pyarrow's parse block: the longest line it can read


def _first_long_line(text: _Text, limit: int) -> int:
    """1-based number of the file's first line longer than ``limit`` bytes (else the first
    data line)."""
    buf = np.frombuffer(text.data, dtype=np.uint8)
    ends = np.concatenate((np.flatnonzero(buf == 10), [buf.size]))
    starts = np.concatenate(([0], ends[:-1] + 1))
    long = np.flatnonzero(ends - starts > limit)
    return int(long[0]) + 1 if long.size else text.header_line + 1


def _text_error(text: _Text, body: bytes, names: list[str], include: list[str]) -> InputError:
    """The first cell of a numeric column that is not a number, as an InputError."""
    delimiter = "," if text.delimiter == " " else text.delimiter
    try:
        table = pacsv.read_csv(
            io.BytesIO(body),
            read_options=pacsv.ReadOptions(column_names=names, block_size=_BLOCK_BYTES),
            parse_options=pacsv.ParseOptions(
                delimiter=delimiter, invalid_row_handler=lambda row: "skip"
            ),
            convert_options=pacsv.ConvertOptions(
                include_columns=include, column_types=dict.fromkeys(include, pa.string())
            ),
        )
    except pa.ArrowInvalid as exc:  # pragma: no cover - a string read does not fail on values
        if "straddl" in str(exc):  # pyarrow: a row longer than a parse block
            return InputError(
                f"{text.name}: line {_first_long_line(text, _BLOCK_BYTES)} is longer than "
                f"{_BLOCK_BYTES >> 20} MiB, the line length limit (a log line holds a few numbers)"
            )
        return InputError(f"{text.name}: cannot be parsed as CSV ({str(exc).splitlines()[0]})")
    best: tuple[int, str, str] | None = None
    for column in include:
        ok = pc.match_substring_regex(table.column(column), _NUMBER_RE)
        first = pc.index(ok, False).as_py()
        if first < 0 or (best is not None and first >= best[0]):
            continue
        cell = str(table.column(column)[first].as_py()).strip()
        if not _is_number(cell):
            best = (first, column, cell)
    if best is None:  # pragma: no cover
        return InputError(f"{text.name}: a numeric column holds text")
    row, column, cell = best
    return InputError(
        f"{text.name}: column {column!r} holds text {cell[:40]!r} at line {_line_of(text, row)}"
    )


# -- building the log -------------------------------------------------------------------------


def _float_column(table: pa.Table, name: str) -> np.ndarray:
    column = table.column(name)
    if column.num_chunks == 1:
        out = column.chunk(0).to_numpy(zero_copy_only=False)
    else:
        out = column.to_numpy()
    return np.asarray(out, dtype=np.float64)


def _time_column(text: _Text, table: pa.Table, name: str) -> tuple[np.ndarray, bool, np.ndarray]:
    """(values relative to the first, integer?, raw float values) from the string column."""
    column = table.column(name)
    if pa.types.is_floating(column.type):
        floats = _float_column(table, name)
        return floats - floats[0], False, floats
    try:
        ints = column.cast(pa.int64()).to_numpy()
        rel = (ints - ints[0]).astype(np.float64)
        return rel, True, ints.astype(np.float64)
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        pass
    try:
        floats = column.cast(pa.float64()).to_numpy()
    except (pa.ArrowInvalid, pa.ArrowNotImplementedError):
        for row, cell in enumerate(column.to_pylist()):
            try:
                float(cell)
            except ValueError:
                raise InputError(
                    f"{text.name}: time column {name!r} holds {str(cell)[:40]!r} at line "
                    f"{_line_of(text, row)}"
                ) from None
        raise  # pragma: no cover
    return floats - floats[0], False, floats


def _build(
    text: _Text,
    table: pa.Table,
    channels: dict[str, int],
    units: dict[str, str | None],
    mapping: Mapping[str, Any] | None,
    warnings: list[str],
) -> tuple[ImuLog, float]:
    names = _unique(text.names)
    n = table.num_rows
    if n < MIN_SAMPLES:
        raise InputError(f"{text.name}: {n} samples, at least {MIN_SAMPLES} are needed")
    src_mapping = {key: text.names[index] for key, index in channels.items()}

    t, t_unit, t0 = _time(text, table, channels, names, units, mapping, warnings)
    out_units: dict[str, str] = {"t": t_unit}
    sensors: dict[str, np.ndarray | None] = {}
    for group in _SENSORS:
        if f"{group}_x" not in channels:
            sensors[group] = None
            continue
        cols = [names[channels[f"{group}_{a}"]] for a in _AXES]
        values = np.column_stack([_float_column(table, c) for c in cols])
        _check_finite(text, values, cols)
        values, out_units[group] = _convert(text, group, values, units.get(group), warnings)
        sensors[group] = np.ascontiguousarray(values)

    q_ref = None
    if "qw" in channels:
        cols = [names[channels[k]] for k in _Q_KEYS]
        q_ref = _quaternion(text, table, cols, src_mapping, warnings)
        if q_ref is None:
            for k in _Q_KEYS:
                src_mapping.pop(k, None)

    if q_ref is not None and sensors["acc"] is not None:
        q_ref = _check_quaternion_order(q_ref, sensors["acc"], warnings)

    movement = None
    if "movement" in channels:
        movement = _movement(
            text, table.column(names[channels["movement"]]), text.names[channels["movement"]]
        )

    dt = np.diff(t)
    median_dt = float(np.median(dt))
    jitter = float(np.std(dt) / median_dt)
    if jitter > JITTER_NOTE:
        warnings.append(
            f"timestamp jitter {100 * jitter:.2f} % (std of dt / median dt); "
            f"dt from {dt.min() * 1e3:.4g} to {dt.max() * 1e3:.4g} ms"
        )
    log = ImuLog(
        t=t,
        acc=sensors["acc"],
        gyr=sensors["gyr"],
        mag=sensors["mag"],
        q_ref=q_ref,
        rate=1.0 / median_dt,
        movement=movement,
        units=out_units,
        mapping=src_mapping,
        warnings=tuple(warnings),
        source=text.name,
    )
    return log, t0


def _time(
    text: _Text,
    table: pa.Table,
    channels: dict[str, int],
    names: list[str],
    units: dict[str, str | None],
    mapping: Mapping[str, Any] | None,
    warnings: list[str],
) -> tuple[np.ndarray, str, float]:
    """(t (n,) s from 0, source unit, first timestamp in s as written)."""
    n = table.num_rows
    if "t" not in channels:
        rate = (mapping or {}).get("rate")
        if rate is None:
            found = ", ".join(repr(x) for x in text.names)
            raise InputError(
                f"{text.name}: no time column recognized (found {found}); name it t or time, or "
                "pass mapping={'t': column} or mapping={'rate': hz}"
            )
        if not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
            raise InputError(f"mapping: rate must be a positive number of Hz, not {rate!r}")
        warnings.append(f"no time column: t = i / {float(rate):g} Hz")
        return np.arange(n, dtype=np.float64) / float(rate), "none", float("nan")
    name = names[channels["t"]]
    rel, _is_int, raw = _time_column(text, table, name)
    bad = ~np.isfinite(raw)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{text.name}: time column {name!r} has a missing or non-finite value at line "
            f"{_line_of(text, row)}"
        )
    steps = np.diff(rel)
    nonpositive = np.flatnonzero(steps <= 0)
    if nonpositive.size:
        row = int(nonpositive[0]) + 1
        kind = "repeats" if steps[row - 1] == 0 else "goes backwards"
        raise InputError(
            f"{text.name}: time {kind} at line {_line_of(text, row)} "
            f"({name} = {raw[row]:.17g} after {raw[row - 1]:.17g})"
        )
    unit = units.get("t")
    if unit is not None and unit.startswith("?"):
        raise InputError(
            f"{text.name}: time unit {unit[1:]!r} of column {name!r} is not s, ms, us or ns"
        )
    if unit is None:
        unit = _guess_time_unit(float(np.median(steps)), canonical=text.names[channels["t"]] == "t")
        if unit != "s":
            warnings.append(
                f"time column {name!r} has no unit: read as {unit} from its median step "
                f"{float(np.median(steps)):.6g}"
            )
    scale = UNIT_SCALE["t"][unit]
    t = rel * scale if scale != 1.0 else rel
    if unit != "s":
        warnings.append(f"time converted from {unit} to s")
    return np.ascontiguousarray(t, dtype=np.float64), unit, float(raw[0]) * scale


def _guess_time_unit(step: float, canonical: bool) -> str:
    """Unit of a time column from its median step: IMU rates lie between 1 Hz and 10 kHz."""
    if canonical and step < 100.0:
        return "s"  # the imulab layout: t in seconds
    if step <= 1.5:
        return "s"
    if step < 100.0:
        return "ms"
    if step < 1e5:
        return "us"
    return "ns"


def _check_finite(text: _Text, values: np.ndarray, cols: list[str]) -> None:
    bad = ~np.isfinite(values)
    if not bad.any():
        return
    rows, axes = np.nonzero(bad)
    row, axis = int(rows[0]), int(axes[0])
    what = "NaN or empty" if np.isnan(values[row, axis]) else "infinite"
    raise InputError(
        f"{text.name}: column {cols[axis]!r} is {what} at line {_line_of(text, row)} "
        "(sensor columns must be finite)"
    )


def _convert(
    text: _Text, group: str, values: np.ndarray, unit: str | None, warnings: list[str]
) -> tuple[np.ndarray, str]:
    target = {"acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}[group]
    if unit is not None and unit.startswith("?"):
        if group == "mag":
            warnings.append(f"mag unit {unit[1:]!r} not recognized: values left as they are")
            return values, "unknown"
        known = ", ".join(UNIT_SCALE[group])
        raise InputError(f"{text.name}: {group} unit {unit[1:]!r} is not one of {known}")
    if unit is None:
        if group == "mag":
            return values, "uT" if text.names and _canonical_mag(text) else "unknown"
        _plausibility(group, values, warnings)
        return values, target
    if unit == "unknown":
        return values, "unknown"
    scale = UNIT_SCALE[group][unit]
    if scale != 1.0:
        values = values * scale
        warnings.append(f"{group} converted from {unit} to {target} (x {scale:.10g})")
    return values, unit


def _canonical_mag(text: _Text) -> bool:
    """The imulab / BROAD layout (mag_x without a unit) is in uT."""
    return "mag_x" in text.names or text.unit_comments.get("mag") == "uT"


def _plausibility(group: str, values: np.ndarray, warnings: list[str]) -> None:
    with np.errstate(over="ignore", invalid="ignore"):
        norm = float(np.median(np.linalg.norm(values, axis=1)))
    if group == "acc" and 0.5 < norm < 1.5:
        warnings.append(
            f"acc has no unit in the header and its median norm is {norm:.3g}: it looks like g; "
            "pass mapping={'units': {'acc': 'g'}} to convert"
        )
    if group == "gyr" and float(np.max(np.abs(values))) > 40.0:
        warnings.append(
            "gyr has no unit in the header and exceeds 40 rad/s: it looks like deg/s; "
            "pass mapping={'units': {'gyr': 'deg/s'}} to convert"
        )


def _quaternion(
    text: _Text,
    table: pa.Table,
    cols: list[str],
    src_mapping: dict[str, str],
    warnings: list[str],
) -> np.ndarray | None:
    q = np.column_stack([_float_column(table, c) for c in cols])
    inf = np.isinf(q)
    if inf.any():
        rows, axes = np.nonzero(inf)
        raise InputError(
            f"{text.name}: column {cols[int(axes[0])]!r} is infinite at line "
            f"{_line_of(text, int(rows[0]))}"
        )
    zero = np.all(q == 0.0, axis=1)
    partial = np.isnan(q).any(axis=1) & ~np.isnan(q).all(axis=1)
    if partial.any():
        row = int(np.flatnonzero(partial)[0])
        raise InputError(
            f"{text.name}: quaternion row at line {_line_of(text, row)} is partly NaN "
            f"({', '.join(cols)} must be all numbers or all NaN)"
        )
    missing = zero | np.isnan(q[:, 0])
    if missing.all():
        if zero.all() and src_mapping.get("qw", "").lower().startswith("field.orientation"):
            warnings.append(
                "orientation columns are all zero (the ROS log has no orientation): ignored"
            )
            return None
        what = "zero" if zero.all() else "zero or NaN"
        raise InputError(
            f"{text.name}: quaternion columns {', '.join(cols)} are {what} in every row"
        )
    if zero.any():
        q[zero] = np.nan
        warnings.append(f"{int(zero.sum())} all-zero quaternion rows treated as missing (NaN)")
    norm = np.linalg.norm(q, axis=1)
    dev = np.abs(norm - 1.0)
    valid = ~np.isnan(dev)
    worst = int(np.flatnonzero(valid)[np.argmax(dev[valid])])
    if dev[worst] > QUAT_NORM_TOL:
        raise InputError(
            f"{text.name}: quaternion columns {', '.join(cols)} are not unit norm "
            f"(|q| = {norm[worst]:.6g} at line {_line_of(text, worst)})"
        )
    if dev[worst] > 1e-6:
        q = q / norm[:, None]
        warnings.append(f"quaternions renormalized (largest | |q| - 1 | was {dev[worst]:.2g})")
    n_missing = int(missing.sum())
    if n_missing:
        warnings.append(f"reference quaternion missing (NaN) in {n_missing} of {q.shape[0]} rows")
    return np.ascontiguousarray(q)


def _gravity_up(q: np.ndarray, acc: np.ndarray, still: np.ndarray) -> float:
    """Median earth-frame up component of the unit specific force rotated by q (wxyz, sensor
    to earth) over the ``still`` samples: about +1 when q follows this project's convention."""
    from imulab.core.quaternion import qrotate

    a = acc[still] / np.linalg.norm(acc[still], axis=1, keepdims=True)
    return float(np.median(qrotate(q[still], a)[:, 2]))


def _check_quaternion_order(q: np.ndarray, acc: np.ndarray, warnings: list[str]) -> np.ndarray:
    """Detect a reference written x, y, z, w under w, x, y, z headers, and reorder it.

    At (near) rest the specific force rotated into the earth frame points up (ENU). Where that
    fails in the stated order but holds with the columns read as x, y, z, w, the columns are
    reordered with a warning; where it fails both ways, a warning says the reference does not
    line up with the accelerometer (another earth frame, or earth-to-sensor quaternions).
    """
    norm = np.linalg.norm(acc, axis=1)
    still = np.isfinite(q).all(axis=1) & (np.abs(norm - 9.80665) < 0.03 * 9.80665)
    if int(still.sum()) < 50:
        return q
    as_given = _gravity_up(q, acc, still)
    if as_given > 0.98:  # within about 11 deg (mounting, linear acceleration)
        return q
    reordered = np.ascontiguousarray(q[:, [3, 0, 1, 2]])
    if _gravity_up(reordered, acc, still) > 0.995:
        warnings.append(
            "reference quaternion columns look like x, y, z, w order (only that way does the "
            "accelerometer at rest point up): reordered to w, x, y, z"
        )
        return reordered
    if as_given > 0.9:
        return q
    warnings.append(
        f"the reference does not line up gravity with the accelerometer at rest (median up "
        f"component {as_given:+.2f}, +1 expected): its earth frame may not be ENU, or its "
        "quaternions may rotate earth to sensor"
    )
    return q


def _movement(text: _Text, column: pa.ChunkedArray, name: str) -> np.ndarray:
    """The (n,) bool mask from a text column of 0/1 (or 0.0/1.0, true/false, yes/no)."""
    cells = pc.utf8_lower(pc.utf8_trim_whitespace(column))
    true = pc.is_in(cells, value_set=pa.array(["1", "1.0", "true", "yes"]))
    false = pc.is_in(cells, value_set=pa.array(["0", "0.0", "false", "no"]))
    first_bad = pc.index(pc.or_(true, false), False).as_py()
    if first_bad >= 0:
        cell = str(column[first_bad].as_py()).strip()
        raise InputError(
            f"{text.name}: column {name!r} must be 0 or 1, not {cell[:20]!r} at line "
            f"{_line_of(text, first_bad)}"
        )
    return (
        np.concatenate([np.asarray(c, dtype=bool) for c in true.chunks])
        if true.num_chunks
        else np.zeros(0, bool)
    )
