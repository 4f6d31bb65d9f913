"""Read IMU logs into an :class:`ImuLog`: the entry point that picks a format and reads it.

:func:`load` asks the format registry (:mod:`imulab.io.formats`) which format claims the file
from its name and first bytes. Binary logs (bags, flight logs) are read by their format module;
text is gunzipped when it starts with the gzip magic, a zip goes to :mod:`imulab.io.archive`
(one zipped log, or a phone export whose per-sensor files are merged), and CSV text is read by
:func:`load_text`: :mod:`imulab.io.textread` finds the header and parses the columns,
:mod:`imulab.io.channels` maps columns to channels, :mod:`imulab.io.normalize` converts time and
units to SI and checks the result, :mod:`imulab.io.units` decides units the header does not give.
Every problem a user can cause raises :class:`imulab.errors.InputError` with one line naming the
column, the line of the file (1-based) or the limit, and the option that fixes it.
"""

from __future__ import annotations

import dataclasses
import io
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import IO, Any

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io import formats
from imulab.io.compression import compression_of, decompressed_head, refuse_compressed_name
from imulab.io.formats import (  # noqa: F401  (the imports register the formats)
    LoadOptions,
    phyphox,
    px4csv,
    sensor_logger,
    text,
)
from imulab.io.formats.source import claimed_path
from imulab.io.normalize import MIN_SAMPLES, finish
from imulab.io.stream import (  # noqa: F401  (re-exported: the loader's limits and budget)
    DECOMPRESS_STEP,
    GUNZIP_INPUT_STEP,
    GZIP_MAGIC,
    MAX_LINE_BYTES,
    WHOLE_TEXT_BYTES,
    Budget,
    LineGuard,
    TextSource,
    open_log_file,
    open_text,
)

__all__ = ["MIN_SAMPLES", "MAX_TEXT_BYTES", "load", "load_text", "text_limit"]

#: Largest decompressed text accepted (bytes); with ``max_rows``, 2 KiB a row at most. A CSV
#: is parsed chunk by chunk (:mod:`imulab.io.stream`), so this bounds the time a bomb costs,
#: not the memory.
MAX_TEXT_BYTES = 64 << 30

Source = str | Path | bytes | bytearray | memoryview | IO[bytes]


def load(
    path_or_buffer: Any,
    mapping: Mapping[str, Any] | None = None,
    filename: str | None = None,
    max_rows: int | None = None,
    max_bytes: int | None = None,
    *,
    topics: Sequence[str] = (),
) -> ImuLog:
    """Read an IMU log: CSV (plain or gzip), a zip (one log or a phone export), a registered
    binary format, or a pandas DataFrame.

    Parameters
    ----------
    path_or_buffer:
        A path (str or Path), the file's bytes, a binary file object or a pandas DataFrame
        (columns named as in a CSV header). Gzip is recognized by its magic bytes.
    mapping:
        The HTTP API's mapping object (the CLI's ``--mapping FILE.json``): channel -> source
        column (``t``, ``acc_x``..``mag_z``, ``qw``..``qz``, ``movement``; None drops it), and
        ``"units": {sensor: unit}``, ``"rate": hz`` (no time column), ``"columns": [names]``
        (a headerless file; ``"_"`` skips a column), ``"frame": "enu" | "ned"``.
    filename:
        Name used in messages and for hints (``Accelerometer.csv``) when a buffer is given.
    max_rows:
        Largest number of data rows accepted (InputError with status 413 beyond it).
    max_bytes:
        Largest decompressed size in bytes, over every layer of a gzip / zip (default
        :func:`text_limit` of ``max_rows``; InputError 413 beyond it).
    topics:
        Topic or message names to read from a multi-stream log (bags, flight logs).

    Returns
    -------
    ImuLog
        t (n,) in s from 0; acc (n, 3) m/s^2; gyr (n, 3) rad/s; mag (n, 3) uT when the unit is
        known (``units["mag"]`` is then the source unit), else as-is with ``units["mag"] ==
        "unknown"``; q_ref (n, 4) wxyz sensor (FLU) to ENU with NaN rows where missing;
        movement (n,) bool; rate = 1 / median dt in Hz; ``updates`` for held channels.
        ``units`` holds the source units, ``mapping`` the source column of each channel,
        ``warnings`` every conversion and decision, each naming the option that overrides it.

    Raises
    ------
    InputError
        Unreadable gzip, empty file, no data rows, no recognizable columns, text or NaN in a sensor
        column, fewer than ``MIN_SAMPLES`` samples, non-increasing time, a non-unit quaternion.
    """
    options = LoadOptions(
        mapping=mapping, topics=tuple(topics), max_rows=max_rows, filename=filename
    )
    if _is_dataframe(path_or_buffer):
        # lazy: frame_io calls back into load_text
        from imulab.io.frame_io import from_dataframe

        return from_dataframe(path_or_buffer, options)
    with claimed_path(path_or_buffer, filename) as claim:  # bags, MCAP, ULog: read from a path
        if claim is not None and not claim[0].extra.get("text"):
            binary, path = claim
            options = dataclasses.replace(options, filename=filename or path.name)
            return finish(binary.read(path, options), mapping, binary.name)
    budget = Budget(text_limit(max_rows) if max_bytes is None else max_bytes)
    with open_text(path_or_buffer, filename, budget) as source:
        log = _load_source(source, mapping, max_rows, budget, options)
    return finish(log, mapping)


def _load_source(
    source: TextSource,
    mapping: Mapping[str, Any] | None,
    max_rows: int | None,
    budget: Budget,
    options: LoadOptions,
) -> ImuLog:
    """A zip, a text format of the registry, or CSV text (chunk by chunk when long)."""
    name = source.name
    if source.zipped:
        # lazy: archive's formats call back into the loader
        from imulab.io.archive import load_zip

        with source.archive() as fh:
            return finish(load_zip(fh, name, mapping, max_rows, budget), mapping)
    head = source.head()
    fmt = formats.detect(head[:4096], name)
    reader = fmt.extra.get("read_bytes") if fmt is not None else None
    if reader is not None:
        return reader(source.read_all(), name, options)[0]  # type: ignore[no-any-return]
    return load_csv(source, mapping, max_rows)


def load_csv(source: TextSource, mapping: Mapping[str, Any] | None, max_rows: int | None) -> ImuLog:
    """The CSV text of ``source``: parsed whole when it is one chunk, else chunk by chunk."""
    head = source.head()
    if source.single:
        return load_text(head, source.name, mapping, max_rows)[0]
    # lazy: the text format calls back into the loader
    from imulab.io.formats.text import read_text_chunks

    return read_text_chunks(head, source.rest(), source.name, mapping, max_rows)[0]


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
    # lazy: the text format calls back into the loader
    from imulab.io.formats.text import read_text

    return read_text(data, name, mapping, max_rows)


def header_columns(path: str | Path, limit: int = 65536) -> list[str]:
    """The column names the loader reads from the first ``limit`` bytes of a text log (plain or
    compressed: gzip, xz, bzip2, zstd): the header cells, or the names a headerless layout
    gets. [] for a zip, a binary format or text without a header the loader understands. For
    the upload page's mapping editor: the same reader as :func:`load`, on the file's head
    only."""
    try:
        with open(path, "rb") as fh:
            head = decompressed_head(fh.read, limit)
    except OSError:
        return []
    if head is None:
        return []
    name, raw = Path(path).name, head
    fmt = formats.detect(raw[:65536], name)
    if raw[:4] == b"PK\x03\x04" or (fmt is not None and not fmt.extra.get("text")):
        return []
    cut = raw.rfind(b"\n")
    # lazy: textread pulls in the layouts and their cycle
    from imulab.io.textread import locate

    try:
        text = locate(raw[: cut + 1] if cut > 0 else raw, name)
    except InputError:
        return []
    return [n for n in text.names if not n.startswith("_skip")]


def text_limit(max_rows: int | None) -> int:
    """Largest decompressed text accepted (bytes) for a row limit."""
    return MAX_TEXT_BYTES if max_rows is None else min(MAX_TEXT_BYTES, 2048 * max_rows + 65536)


def _is_dataframe(obj: Any) -> bool:
    return type(obj).__name__ == "DataFrame" and hasattr(obj, "columns")


def _read_bytes(source: Source, filename: str | None) -> tuple[bytes, str]:
    if isinstance(source, (str, Path)):
        path = Path(source)
        with open_log_file(path) as fh:
            return fh.read(), filename or path.name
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


def _decompress(raw: bytes, name: str, limit: int | Budget) -> bytes:
    """Decompress ``raw`` (every member or stream) when it starts with the magic of gzip, xz,
    bzip2 or zstd, refusing > limit bytes.

    The output is produced in steps of at most ``DECOMPRESS_STEP`` bytes, each charged to the
    budget and scanned for line breaks (:func:`imulab.io.stream.text_blocks`), so a bomb stops
    at the limit, and a one-line file at ``MAX_LINE_BYTES``. ``limit`` is a byte count or the
    :class:`Budget` shared with the outer layers of the file. Plain data is returned as it is.
    """
    budget = limit if isinstance(limit, Budget) else Budget(limit)
    if compression_of(raw) is None:
        refuse_compressed_name(name)
        return raw
    # BytesIO grows one buffer in place and getvalue() hands it over without a copy (a list of
    # chunks joined at the end would hold the text twice).
    out = io.BytesIO()
    with open_text(raw, name, budget) as source:
        for block in source.blocks():
            out.write(block)
    return out.getvalue()
