"""Delimited text logs (CSV, TSV, whitespace; plain or gzip): the format the others fall back to."""

from __future__ import annotations

from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa

from imulab.core.log import ImuLog
from imulab.io.channels import choose_columns
from imulab.io.formats import LoadOptions, LogFormat, register
from imulab.io.normalize import build
from imulab.io.textread import locate, parse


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
    table = parse(text, channels, max_rows, warnings)
    result = build(text, table, channels, units, mapping, warnings)
    del table  # the log holds numpy copies; the Arrow columns go back to the pool now
    pa.default_memory_pool().release_unused()
    return result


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
