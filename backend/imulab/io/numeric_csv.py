"""The compiled parse of a numeric CSV body (``imucore/csvnum.h``, ``_core.csv_numbers``): the
rows of a sensor log written as plain decimals, read about twice as fast as pyarrow's CSV
reader on one thread (``imulab bench --only parse``) and straight into each sensor's (n, 3)
array, so no column is copied into place afterwards.

It reads only what it can read exactly: every row with the header's field count, every read
field a decimal in the strict form ``-?[0-9]+(\\.[0-9]+)?([eE][-+]?[0-9]+)?`` (19 significant
digits at most), each the correctly rounded double (pyarrow's bits; tests/io/test_numeric_csv.py
checks them against it). In a sensor triad's or the quaternion's columns a null token (an
empty cell, nan, NA, ... as pyarrow reads them) is NaN, what pyarrow's null becomes in those
arrays. A body with anything else (a quote, a null elsewhere, a row of another length, spaces)
is left to pyarrow whole, so its values, warnings and messages are pyarrow's, as before this
path existed.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from imulab import _core

#: Most fields a row may have for the compiled parse (csrc/python/bind_csv.c).
MAX_FIELDS = 256

#: Kinds of a read field (imucore/csvnum.h): a number, a 0 / 1 flag, a number or a null token.
NUMBER, FLAG, NULLABLE = 0, 1, 2

#: False sends every body to pyarrow (``IMULAB_COMPILED_CSV=0``; the tests compare both paths).
ENABLED = os.environ.get("IMULAB_COMPILED_CSV", "1") != "0"


#: Bytes whose presence in a piece of text its reader asks about (:func:`census`): what
#: :func:`imulab.io.textread.clean` evens out (spaces and tabs, ``%`` and ``//`` comment lines,
#: CR line ends), a quote (such a text is pyarrow's to parse) and a ``#`` comment.
MARKS = b' \t%/"#\r'


def census(data: bytes | memoryview) -> tuple[int, frozenset[bytes]]:
    """The line breaks of ``data`` (LF, or CR in text without LF: old Mac text) and which of
    :data:`MARKS` it holds, in one pass (``_core.csv_census``, without the GIL): 3.4 GB/s here,
    where the seven ``in`` scans and numpy's count it replaces read a chunk eight times."""
    count, found = _core.csv_census(data, b"\n", MARKS)
    marks = frozenset(MARKS[k : k + 1] for k in range(len(MARKS)) if found >> k & 1)
    if count == 0 and b"\r" in marks:
        count = bytes(data).count(b"\r")
    return count, marks


@dataclass(frozen=True)
class Chunk:
    """The parsed rows of one body: ``table`` holds the columns outside ``groups`` (every
    column, when pyarrow parsed it), ``groups`` maps a group's column names (a sensor's x, y,
    z) to its (num_rows, k) float64 array."""

    table: pa.Table
    num_rows: int
    groups: dict[tuple[str, ...], np.ndarray] = field(default_factory=dict)


def compiled_parse(
    body: bytes | memoryview,
    delimiter: str,
    names: Sequence[str],
    include: Sequence[str],
    types: dict[str, pa.DataType],
    breaks: int,
    groups: Sequence[tuple[str, ...]] = (),
    flags: Sequence[str] = (),
    pool: pa.MemoryPool | None = None,
) -> Chunk | None:
    """The rows of ``body`` (data rows, no header, no quote character in the text) as pyarrow
    would parse the ``include`` columns of the fields ``names``: float64 for the columns typed
    in ``types``, and at most one untyped column (the time) inferred as pyarrow does for
    numbers: int64 when every value is an integer that fits, float64 otherwise; the string
    columns of ``flags`` (a movement flag) hold exactly 0 or 1. The columns of each group of
    ``groups`` (all in ``include``) come as one (rows, k) array, a null token there NaN.
    ``breaks``: the line breaks of ``body`` or of the text it comes from (an upper bound: the
    rows are at most one more). ``pool``: where the arrays live
    (numpy's memory without one).

    None when it does not apply (another type, more than one untyped column, a multi-byte
    delimiter, too many fields) or a row is not in the strict numeric form: the caller hands
    the body to pyarrow.
    """
    untyped = [c for c in include if c not in types]
    if (
        not ENABLED
        or len(delimiter.encode()) != 1
        or len(names) > MAX_FIELDS
        or len(untyped) > 1
        or any(types[c] != pa.float64() for c in include if c in types and c not in flags)
        or any(types.get(c) != pa.string() for c in flags)
    ):
        return None
    cap = breaks + 1
    grouped = {c: (g, k) for g in groups for k, c in enumerate(g)}
    arrays = {g: _empty((cap, len(g)), np.float64, pool) for g in groups}
    single = {c: _empty((cap,), np.float64, pool) for c in include if c not in grouped}
    wanted = set(include)
    targets = tuple(
        None
        if c not in wanted
        else (arrays[grouped[c][0]], grouped[c][1], NULLABLE)
        if c in grouped
        else (single[c], 0, FLAG if c in flags else NUMBER)
        for c in names
    )
    time = untyped[0] if untyped else None
    ints = _empty((cap,), np.int64, pool) if time is not None else None
    int_field = list(names).index(time) if time is not None else -1
    try:
        rows, all_int, _, complete = _core.csv_numbers(
            body, delimiter.encode(), targets, int_field, ints
        )
    except ValueError:  # more rows than ``breaks`` allows: a miscount is pyarrow's to parse
        return None
    if not complete:
        return None
    exact = ints[:rows] if ints is not None and all_int else None  # the time as int64
    columns = {
        c: _column(a[:rows], c in flags, exact if c == time else None, pool)
        for c, a in single.items()
    }
    return Chunk(pa.table(columns), rows, {g: a[:rows] for g, a in arrays.items()})


def _empty(shape: tuple[int, ...], dtype: type, pool: pa.MemoryPool | None) -> np.ndarray:
    """An uninitialised array in ``pool``'s memory (numpy's without a pool). In the parse's
    pool (jemalloc) the parsed columns live where pyarrow's parse puts them, so their pages go
    back to the system with the pool's; in glibc's heap, freed by another thread than the parse
    thread that took them, they stayed resident (a 20 M-row upload 2.85 -> 3.15 GB)."""
    if pool is None:
        return np.empty(shape, dtype)
    count = int(np.prod(shape))
    size = max(count * np.dtype(dtype).itemsize, 1)
    buffer = pa.allocate_buffer(size, memory_pool=pool)
    return np.frombuffer(buffer, dtype=dtype, count=count).reshape(shape)


def _column(
    values: np.ndarray, flag: bool, ints: np.ndarray | None, pool: pa.MemoryPool | None
) -> pa.Array:
    """A parsed column as pyarrow gives it: a flag's 0.0 / 1.0 as the strings "0" / "1", a time
    of integers as int64 (``ints``), else the float64 values (no copy)."""
    if flag:
        one = pa.array(values == 1.0)
        return pc.if_else(one, pa.scalar("1"), pa.scalar("0"), memory_pool=pool)
    return pa.array(ints if ints is not None else values)
