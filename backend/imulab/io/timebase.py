"""The time base of a parsed log: the time column read, checked (finite, increasing), its unit
found, exact repeated rows dropped, the median step and its statistics, the sample rate checked.
Every whole-log pass runs in blocks of :data:`~imulab.io.parsed_columns.BLOCK_ROWS` rows.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from typing import Any

import numpy as np
import pyarrow as pa

from imulab.errors import InputError
from imulab.io import parsed_columns
from imulab.io.columns import SENSORS, UNIT_SCALE
from imulab.io.parsed_columns import BuildInput, Parsed
from imulab.io.textread import PARSE_POOL, Text, line_of

#: Sample rates accepted (Hz): an IMU log outside them has a broken time column.
MIN_RATE_HZ = 1e-3
MAX_RATE_HZ = 1e6


def time_column(
    text: Text, holder: Parsed, name: str
) -> tuple[np.ndarray | None, bool, np.ndarray, bool]:
    """(values relative to the first, integer?, raw float values, date-times?) from the parsed
    column, which leaves ``holder``. Decimal times give None for the relative values:
    :func:`read_time` makes them from the raw values in place once it has checked those (one
    (n,) array). Date-times (ISO 8601 text, which the parser reads as timestamps) come as int64
    ns since the epoch, whatever their precision."""
    column = holder.table.column(name)
    holder.drop([name])
    if pa.types.is_timestamp(column.type):
        column = column.cast(pa.timestamp("ns", tz=column.type.tz))
        return (*_integer_times(column), True)
    if pa.types.is_floating(column.type):
        floats = parsed_columns.float_column(pa.table({name: column}), name)
        del column  # the parsed column goes before anything else comes
        PARSE_POOL.release_unused()
        return None, False, floats, False
    try:
        return (*_integer_times(column), False)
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
                    f"{line_of(text, row)}"
                ) from None
        raise  # pragma: no cover
    return None, False, floats, False


def _integer_times(column: pa.ChunkedArray) -> tuple[np.ndarray, bool, np.ndarray]:
    """(values relative to the first, True, raw values) of an integer or timestamp column, the
    differences taken in int64 (exact for epoch nanoseconds)."""
    ints = column.cast(pa.int64()).to_numpy()
    rel = (ints - ints[0]).astype(np.float64)
    return rel, True, ints.astype(np.float64)


#: Steps a median's candidate is taken from (spread over the log).
MEDIAN_SAMPLE_STEPS = 100_001


def _first_not_increasing(values: np.ndarray, offset: float) -> int | None:
    """The first row i >= 1 where values[i] - offset <= values[i - 1] - offset (the check of
    the relative times, without making them), in blocks; None when they increase."""
    for start in range(0, values.shape[0] - 1, parsed_columns.BLOCK_ROWS):
        block = values[start : start + parsed_columns.BLOCK_ROWS + 1] - offset
        bad = np.flatnonzero(block[1:] <= block[:-1])
        if bad.size:
            return start + int(bad[0]) + 1
    return None


def median_step_of(t: np.ndarray) -> float:
    """``np.median(np.diff(t))`` of t (n,), n >= 2, exactly, without the (n - 1,) copy when it
    can: most logs step evenly, so the median of a spread sample of steps is also the value of
    the middle steps of the whole log; counting, in blocks, the steps below it and equal to it
    proves that (or the full median is taken)."""
    n = t.shape[0] - 1
    every = max(1, n // MEDIAN_SAMPLE_STEPS)
    picked = np.arange(0, n, every)
    candidate = float(np.median(t[picked + 1] - t[picked]))
    below = equal = 0
    for d in _step_blocks(t):
        below += int(np.count_nonzero(d < candidate))
        equal += int(np.count_nonzero(d == candidate))
    middle = (n - 1) // 2, n // 2  # the one or two middle ranks numpy's median averages
    if below <= middle[0] and middle[1] < below + equal:
        return candidate  # (c + c) / 2 == c: the same bits as numpy's mean of the two
    return float(np.median(np.diff(t), overwrite_input=True))


def _step_blocks(t: np.ndarray) -> Iterator[np.ndarray]:
    """The steps diff(t) of t (n,), n >= 2, as consecutive blocks of up to BLOCK_ROWS."""
    n = t.shape[0] - 1
    return (
        np.diff(t[i : min(i + parsed_columns.BLOCK_ROWS, n) + 1])
        for i in range(0, n, parsed_columns.BLOCK_ROWS)
    )


def step_stats(
    t: np.ndarray, median: float | None = None, below: float | None = None
) -> tuple[float, float, float, float]:
    """Median (``median`` when already known), standard deviation, min and max of the steps
    dt = diff(t) of t (n,) s, n >= 2, a block of steps at a time (no (n - 1,) copy); the
    standard deviation, min and max of the steps up to ``below`` s only, when given (the
    steps between a log's gaps)."""

    def kept() -> Iterator[np.ndarray]:
        return (d if below is None else d[d <= below] for d in _step_blocks(t))

    n, total, low, high = 0, 0.0, math.inf, -math.inf
    for d in kept():
        if d.size:
            n, total = n + d.size, total + float(d.sum())
            low, high = min(low, float(d.min())), max(high, float(d.max()))
    mean = total / max(n, 1)
    std = math.sqrt(sum(float(np.square(d - mean).sum()) for d in kept()) / max(n, 1))
    return median_step_of(t) if median is None else median, std, low, high


#: A time step longer than this many median steps is a gap (four samples or more missing).
GAP_STEPS = 5.0


def gaps(t: np.ndarray, median: float) -> tuple[int, float, int, float]:
    """The gaps of t (n,) s, n >= 2, whose median step is ``median`` s: (how many steps are
    longer than GAP_STEPS median steps, the longest step in s, the index i of its start t[i],
    the seconds those steps span in all); a block of steps at a time."""
    limit = GAP_STEPS * median
    count, longest, at, span, start = 0, 0.0, 0, 0.0, 0
    for d in _step_blocks(t):
        long = d > limit
        if long.any():
            count += int(long.sum())
            span += float(d[long].sum())
            i = int(np.argmax(d))
            if d[i] > longest:
                longest, at = float(d[i]), start + i
        start += d.size
    return count, longest, at, span


def drop_repeats(src: BuildInput) -> list[Any]:
    """Drop rows that repeat the row before exactly (time and every channel read; x-IMU3 logs
    write some rows twice), with a warning and their count. A repeated time with other values
    is left for :func:`read_time` to refuse (with the options that fix it). Returns the time
    column (:func:`time_column`, of the rows kept); the parsed time column leaves the table."""
    holder = src.holder
    rel, is_int, raw, dated = time_column(src.text, holder, src.column("t"))
    column: list[Any] = [rel, is_int, raw, dated]
    del rel
    if raw.size < 2 or not np.all(np.isfinite(raw)):
        return column
    same = np.flatnonzero(raw[1:] == raw[:-1]) + 1  # (finite: == is diff == 0, no temporary)
    if same.size == 0:
        return column
    cols = [src.names[i] for k, i in src.channels.items() if k not in ("t", "movement")]
    if not cols:
        return column
    values = holder.gather(cols)
    prev, cur = values[same - 1], values[same]
    equal = np.all((cur == prev) | (np.isnan(cur) & np.isnan(prev)), axis=1)
    if not equal.any():
        return column
    keep = np.ones(raw.size, bool)
    keep[same[equal]] = False
    src.warnings.append(
        f"dropped {int(equal.sum())} exact duplicate rows (same time and values as the row before)"
    )
    holder.keep_rows(keep)
    # the first row is never a repeat: rel stays relative to it
    rel = column[0]
    return [None if rel is None else rel[keep], is_int, raw[keep], dated]


def read_time(
    src: BuildInput, column: list[Any] | None = None
) -> tuple[np.ndarray, str, float, float]:
    """(t (n,) s from 0, source unit, first timestamp in s as written, median step of t in s,
    the rate's); ``column`` is the time column already read, [rel, is_int, raw, dated]
    (:func:`time_column`): emptied here, so the raw values are freed as soon as they are
    checked."""
    text, holder, channels, warnings = src.text, src.holder, src.channels, src.warnings
    if "t" not in channels:
        return _time_from_rate(text, holder.num_rows, src.mapping, warnings)
    name = src.column("t")
    given_rate = (src.mapping or {}).get("rate")
    if given_rate is not None:
        warnings.append(
            f"the rate given ({given_rate} Hz) is not used: the log has a time column "
            f'{name!r}; to use the rate instead, pass --map t= (API: mapping field "t": null)'
        )
    rel, _is_int, raw, dated = column if column is not None else time_column(text, holder, name)
    if column is not None:
        column.clear()  # the caller's reference: raw goes once checked
    raw0 = float(raw[0])
    rel = _checked_relative(text, name, rel, raw)
    del raw
    given = src.units.get("t")
    if dated and given is None:
        given = "ns"
        warnings.append(f"time column {name!r} holds date-times: read as ns since the epoch")
    unit, median_step = _time_unit(text, channels, name, rel, given, warnings)
    scale = UNIT_SCALE["t"][unit]
    t = rel * scale if scale != 1.0 else rel
    del rel
    if unit != "s":
        warnings.append(f"time converted from {unit} to s")
    if median_step is None or scale != 1.0:  # the steps of t itself, in s
        median_step = median_step_of(t)
    with np.errstate(divide="ignore", over="ignore"):
        rate = 1.0 / median_step
    check_rate(rate, f"{text.name}: the sample rate (1 / median step of {name!r} in {unit})")
    return np.ascontiguousarray(t, dtype=np.float64), unit, raw0 * scale, median_step


def _time_from_rate(
    text: Text, n: int, mapping: Mapping[str, Any] | None, warnings: list[str]
) -> tuple[np.ndarray, str, float, float]:
    """:func:`read_time` of a log without a time column: t = i / rate from the mapping's rate."""
    rate = (mapping or {}).get("rate")
    if rate is None:
        found = ", ".join(repr(x) for x in text.names)
        raise InputError(
            f"{text.name}: no time column recognized (found {found}); pass --map t=COLUMN "
            'or --rate HZ (API: mapping field "t" or "rate")'
        )
    if isinstance(rate, bool) or not isinstance(rate, (int, float)):
        raise InputError(
            f"--rate / mapping rate must be a number of Hz (a JSON number, not a "
            f"{type(rate).__name__}), got {rate!r}"
        )
    if not math.isfinite(rate) or rate <= 0:
        raise InputError(f"--rate / mapping rate must be a positive number of Hz, not {rate!r}")
    check_rate(float(rate), "--rate / mapping rate")
    warnings.append(f"no time column: t = i / {float(rate):g} Hz")
    t = np.arange(n, dtype=np.float64) / float(rate)
    return t, "none", float("nan"), median_step_of(t)


def _checked_relative(text: Text, name: str, rel: np.ndarray | None, raw: np.ndarray) -> np.ndarray:
    """The times (n,) relative to the first, after the checks that every raw time is finite
    and that they increase (InputError naming the line otherwise). Decimal times (rel None)
    are made relative in raw itself (the bits of raw - raw0)."""
    bad = ~np.isfinite(raw)
    if bad.any():
        row = int(np.flatnonzero(bad)[0])
        raise InputError(
            f"{text.name}: time column {name!r} has a missing or non-finite value at line "
            f"{line_of(text, row)}"
        )
    raw0 = float(raw[0])
    back = _first_not_increasing(raw, raw0) if rel is None else _first_not_increasing(rel, 0.0)
    if back is not None:
        pair = raw[back - 1 : back + 1] - raw0 if rel is None else rel[back - 1 : back + 1]
        kind = "repeats" if pair[1] == pair[0] else "goes backwards"
        same = " with other values" if kind == "repeats" else ""
        raise InputError(
            f"{text.name}: time {kind} at line {line_of(text, back)}{same} "
            f"({name} = {float(raw[back])!r} after {float(raw[back - 1])!r}); if the samples are "
            "evenly spaced, pass --rate HZ --map t= to ignore the time column (API: mapping "
            'fields "rate" and "t": null)'
        )
    if rel is None:
        rel = raw if raw.flags.writeable else raw.copy()
        rel -= raw0
    return rel


def _time_unit(
    text: Text,
    channels: dict[str, int],
    name: str,
    rel: np.ndarray,
    unit: str | None,
    warnings: list[str],
) -> tuple[str, float | None]:
    """The time column's unit (given, or guessed from the median step of the relative times
    rel (n,), with a warning) and that median step when it was needed (None otherwise)."""
    if unit is not None and unit.startswith("?"):
        raise InputError(
            f"{text.name}: time unit {unit[1:]!r} of column {name!r} is not s, ms, us or ns; "
            "set it with " + units_hint("t")
        )
    if unit is not None:
        return unit, None
    imulab_layout = text.names[channels["t"]] == "t" and any(
        f"{g}_x" in text.names for g in SENSORS
    )
    median_step = median_step_of(rel)
    unit = guess_time_unit(median_step, canonical=imulab_layout)
    if unit != "s":
        warnings.append(
            f"time column {name!r} has no unit: read as {unit} from its median step "
            f"{median_step:.6g}; override with " + units_hint("t")
        )
    return unit, median_step


def check_rate(rate: float, what: str) -> None:
    """InputError unless ``rate`` (Hz) is finite and in [MIN_RATE_HZ, MAX_RATE_HZ]."""
    if not (math.isfinite(rate) and MIN_RATE_HZ <= rate <= MAX_RATE_HZ):
        raise InputError(
            f"{what} must be a number of Hz in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], got {rate:g}; "
            "if the time column is not in seconds, set its unit with " + units_hint("t")
        )


def guess_time_unit(step: float, canonical: bool) -> str:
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


def units_hint(group: str) -> str:
    """The options that set ``group``'s unit: CLI and API spellings."""
    known = {"t": "s|ms|us|ns", "acc": "m/s^2|g|mg", "gyr": "rad/s|deg/s", "mag": "uT|gauss|nT"}
    return f'--units {group}={known[group]} (API: mapping field "units": {{"{group}": "..."}})'
