"""From parsed columns to an :class:`ImuLog`: time, units, quaternions, the movement mask."""

from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from imulab.core.frames import ned_log_to_enu, ned_quaternion_to_enu
from imulab.core.log import ImuLog
from imulab.core.quaternion import qrotate
from imulab.core.units import GRAVITY
from imulab.errors import InputError
from imulab.io import motion, units
from imulab.io.columns import UNIT_SCALE
from imulab.io.textread import PARSE_POOL, Text, line_of, unique

#: Fewest samples a log may have.
MIN_SAMPLES = 10
#: Largest deviation of |q| from 1 accepted (then rows are renormalized).
QUAT_NORM_TOL = 1e-2
#: Jitter (std of dt / median dt) above which the loader says so in the warnings.
JITTER_NOTE = 1e-3

_SENSORS = ("acc", "gyr", "mag")
_AXES = ("x", "y", "z")
_Q_KEYS = ("qw", "qx", "qy", "qz")

# -- building the log -------------------------------------------------------------------------
#: Sample rates accepted (Hz): an IMU log outside them has a broken time column.
MIN_RATE_HZ = 1e-3
MAX_RATE_HZ = 1e6


def _float_column(table: pa.Table, name: str) -> np.ndarray:
    """The float column ``name`` as (n,) float64: a view of its one chunk, or a numpy copy
    filled chunk by chunk (numpy's memory, which a free hands back to the system at once, not
    an Arrow concatenation held by Arrow's pool)."""
    column = table.column(name)
    if column.num_chunks == 1:
        return np.asarray(column.chunk(0).to_numpy(zero_copy_only=False), dtype=np.float64)
    out = np.empty((table.num_rows, 1))
    fill_columns(out, table, [name], 0)
    return out[:, 0]


def _stack(table: pa.Table, names: list[str]) -> np.ndarray:
    """The float columns ``names`` of ``table`` as one new (n, len(names)) float64 array."""
    out = np.empty((table.num_rows, len(names)), dtype=np.float64)
    fill_columns(out, table, names, 0)
    return out


def fill_columns(out: np.ndarray, table: pa.Table, names: Sequence[str], row0: int) -> None:
    """Write the float columns ``names`` of ``table`` into the columns of ``out`` (m, k) from
    row ``row0`` on, chunk by chunk (no concatenated copy of a column on the way)."""
    for j, name in enumerate(names):
        row = row0
        for chunk in table.column(name).chunks:
            values = chunk.to_numpy(zero_copy_only=False)
            out[row : row + values.shape[0], j] = values
            row += values.shape[0]


class Parsed:
    """The parsed columns handed to :func:`build`, which drops each column once it holds its
    converted copy: the log's arrays replace the parsed ones instead of adding to them.

    ``table`` holds parsed columns; ``stacked`` maps the column names of a sensor or the
    quaternion to their (n, k) float64 array already stacked (a long text fills these chunk by
    chunk). ``uses`` counts the channels read from each column (a column mapped to two
    channels is dropped after the second).
    """

    def __init__(self, table: pa.Table, stacked: dict[tuple[str, ...], np.ndarray] | None = None):
        self.table = table
        self.stacked = dict(stacked or {})
        self.uses: Counter[str] = Counter()

    @property
    def num_rows(self) -> int:
        if self.table.num_columns or not self.stacked:
            return int(self.table.num_rows)
        return int(next(iter(self.stacked.values())).shape[0])

    def take(self, names: list[str]) -> np.ndarray:
        """The float columns ``names`` as an (n, k) float64 array, then :meth:`drop` them."""
        values = self.stacked.pop(tuple(names), None)
        if values is None:
            values = _stack(self.table, names)
        self.drop(names)
        return values

    def gather(self, names: list[str]) -> np.ndarray:
        """The float columns ``names`` as a new (n, k) array (from the table or the stacks)."""
        where = {c: (arr, j) for key, arr in self.stacked.items() for j, c in enumerate(key)}
        parts = [
            where[c][0][:, where[c][1]] if c in where else _float_column(self.table, c)
            for c in names
        ]
        return np.column_stack(parts)

    def keep_rows(self, keep: np.ndarray) -> None:
        """Keep the rows where the (n,) bool ``keep`` is True, in the table and the stacks."""
        self.table = self.table.filter(pa.array(keep))
        self.stacked = {k: np.ascontiguousarray(v[keep]) for k, v in self.stacked.items()}

    def drop(self, names: list[str]) -> None:
        """One use of each of ``names`` done; a column without uses left leaves the table."""
        self.stacked.pop(tuple(names), None)
        gone = []
        for name in names:
            self.uses[name] -= 1
            if self.uses[name] <= 0 and name in self.table.column_names and name not in gone:
                gone.append(name)
        if gone:
            self.table = self.table.drop_columns(gone)
            PARSE_POOL.release_unused()


def _time_column(
    text: Text, holder: Parsed, name: str
) -> tuple[np.ndarray | None, bool, np.ndarray]:
    """(values relative to the first, integer?, raw float values) from the parsed column,
    which leaves ``holder``. Decimal times give None for the relative values: :func:`_time`
    makes them from the raw values in place once it has checked those (one (n,) array)."""
    column = holder.table.column(name)
    holder.drop([name])
    if pa.types.is_floating(column.type):
        floats = _float_column(pa.table({name: column}), name)
        del column  # the parsed column goes before anything else comes
        PARSE_POOL.release_unused()
        return None, False, floats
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
                    f"{line_of(text, row)}"
                ) from None
        raise  # pragma: no cover
    return None, False, floats


def build(
    text: Text,
    parsed: pa.Table | Parsed,
    channels: dict[str, int],
    units: dict[str, str | None],
    mapping: Mapping[str, Any] | None,
    warnings: list[str],
) -> tuple[ImuLog, float]:
    """The log (and its first timestamp as written, s) from the parsed columns.

    Given a :class:`Parsed`, its columns are dropped as they are converted (pass it without
    keeping another reference to its table, and the peak memory is the log plus one triad).
    """
    holder = parsed if isinstance(parsed, Parsed) else Parsed(parsed)
    names = unique(text.names)
    holder.uses = Counter(names[i] for i in channels.values())
    n = holder.num_rows
    if n < MIN_SAMPLES:
        raise InputError(f"{text.name}: {n} samples, at least {MIN_SAMPLES} are needed")
    src_mapping = {key: text.names[index] for key, index in channels.items()}
    column = None
    if "t" in channels:
        column = _drop_repeats(text, holder, channels, names, warnings)

    t, t_unit, t0, median_dt = _time(
        text, holder, channels, names, units, mapping, warnings, column
    )
    del column
    out_units: dict[str, str] = {"t": t_unit}
    sensors: dict[str, np.ndarray | None] = {}
    for group in _SENSORS:
        if f"{group}_x" not in channels:
            sensors[group] = None
            continue
        cols = [names[channels[f"{group}_{a}"]] for a in _AXES]
        if (
            group == "acc"
            and _gravity_free(src_mapping["acc_x"])
            and "acc_x" not in (mapping or {})
        ):
            warnings.append(
                f"{src_mapping['acc_x']!r}...: linear acceleration (gravity removed) is not a "
                "specific force: not used as the accelerometer (no inclination from it); map "
                "the acceleration with gravity with --map acc_x=COLUMN ..."
            )
            for a in _AXES:
                src_mapping.pop(f"acc_{a}", None)
            holder.drop(cols)
            sensors[group] = None
            continue
        values = holder.take(cols)
        _check_finite(text, values, cols)
        acc_si = sensors.get("acc")
        values, out_units[group] = _convert(
            text, group, values, units.get(group), warnings, t, acc_si
        )
        sensors[group] = np.ascontiguousarray(values)

    q_ref = None
    if "qw" in channels:
        cols = [names[channels[k]] for k in _Q_KEYS]
        q_ref = _quaternion(text, holder.take(cols), cols, src_mapping, warnings)
        if q_ref is None:
            for k in _Q_KEYS:
                src_mapping.pop(k, None)

    movement = None
    if "movement" in channels:
        name = names[channels["movement"]]
        movement = _movement(text, holder.table.column(name), text.names[channels["movement"]])
        holder.drop([name])

    _, std_dt, dt_min, dt_max = _step_stats(t, median_dt)
    jitter = std_dt / median_dt
    if jitter > JITTER_NOTE:
        warnings.append(
            f"timestamp jitter {100 * jitter:.2f} % (std of dt / median dt); "
            f"dt from {dt_min * 1e3:.4g} to {dt_max * 1e3:.4g} ms"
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


#: Steps a median's candidate is taken from (spread over the log).
MEDIAN_SAMPLE_STEPS = 100_001


def _first_not_increasing(values: np.ndarray, offset: float) -> int | None:
    """The first row i >= 1 where values[i] - offset <= values[i - 1] - offset (the check of
    the relative times, without making them), in blocks; None when they increase."""
    for start in range(0, values.shape[0] - 1, _BLOCK_ROWS):
        block = values[start : start + _BLOCK_ROWS + 1] - offset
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
    """The steps diff(t) of t (n,), n >= 2, as consecutive blocks of up to _BLOCK_ROWS."""
    n = t.shape[0] - 1
    return (np.diff(t[i : min(i + _BLOCK_ROWS, n) + 1]) for i in range(0, n, _BLOCK_ROWS))


def _step_stats(t: np.ndarray, median: float | None = None) -> tuple[float, float, float, float]:
    """Median (``median`` when already known), standard deviation, min and max of the steps
    dt = diff(t) of t (n,) s, n >= 2, a block of steps at a time (no (n - 1,) copy)."""
    n = t.shape[0] - 1
    total, low, high = 0.0, math.inf, -math.inf
    for d in _step_blocks(t):
        total += float(d.sum())
        low, high = min(low, float(d.min())), max(high, float(d.max()))
    mean = total / n
    std = math.sqrt(sum(float(np.square(d - mean).sum()) for d in _step_blocks(t)) / n)
    return median_step_of(t) if median is None else median, std, low, high


def _drop_repeats(
    text: Text, holder: Parsed, channels: dict[str, int], names: list[str], warnings: list[str]
) -> list[Any]:
    """Drop rows that repeat the row before exactly (time and every channel read; x-IMU3 logs
    write some rows twice), with a warning and their count. A repeated time with other values
    is left for :func:`_time` to refuse (with the options that fix it). Returns the time
    column (:func:`_time_column`, of the rows kept); the parsed time column leaves the table."""
    tname = names[channels["t"]]
    rel, is_int, raw = _time_column(text, holder, tname)
    column: list[Any] = [rel, is_int, raw]
    del rel
    if raw.size < 2 or not np.all(np.isfinite(raw)):
        return column
    same = np.flatnonzero(raw[1:] == raw[:-1]) + 1  # (finite: == is diff == 0, no temporary)
    if same.size == 0:
        return column
    cols = [names[i] for k, i in channels.items() if k not in ("t", "movement")]
    if not cols:
        return column
    values = holder.gather(cols)
    prev, cur = values[same - 1], values[same]
    equal = np.all((cur == prev) | (np.isnan(cur) & np.isnan(prev)), axis=1)
    if not equal.any():
        return column
    keep = np.ones(raw.size, bool)
    keep[same[equal]] = False
    warnings.append(
        f"dropped {int(equal.sum())} exact duplicate rows (same time and values as the row before)"
    )
    holder.keep_rows(keep)
    # the first row is never a repeat: rel stays relative to it
    rel = column[0]
    return [None if rel is None else rel[keep], is_int, raw[keep]]


def _time(
    text: Text,
    holder: Parsed,
    channels: dict[str, int],
    names: list[str],
    units: dict[str, str | None],
    mapping: Mapping[str, Any] | None,
    warnings: list[str],
    column: list[Any] | None = None,
) -> tuple[np.ndarray, str, float, float]:
    """(t (n,) s from 0, source unit, first timestamp in s as written, median step of t in s,
    the rate's); ``column`` is the time
    column already read, [rel, is_int, raw] (:func:`_time_column`): emptied here, so the raw
    values are freed as soon as they are checked."""
    n = holder.num_rows
    if "t" not in channels:
        rate = (mapping or {}).get("rate")
        if rate is None:
            found = ", ".join(repr(x) for x in text.names)
            raise InputError(
                f"{text.name}: no time column recognized (found {found}); pass --map t=COLUMN "
                'or --rate HZ (API: mapping field "t" or "rate")'
            )
        if not isinstance(rate, (int, float)) or not math.isfinite(rate) or rate <= 0:
            raise InputError(f"--rate / mapping rate must be a positive number of Hz, not {rate!r}")
        check_rate(float(rate), "--rate / mapping rate")
        warnings.append(f"no time column: t = i / {float(rate):g} Hz")
        t = np.arange(n, dtype=np.float64) / float(rate)
        return t, "none", float("nan"), median_step_of(t)
    name = names[channels["t"]]
    rel, _is_int, raw = column if column is not None else _time_column(text, holder, name)
    if column is not None:
        column.clear()  # the caller's reference: raw goes once checked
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
            f"({name} = {raw[back]:.17g} after {raw[back - 1]:.17g}); if the samples are evenly "
            "spaced, pass --rate HZ --map t= to ignore the time column (API: mapping fields "
            '"rate" and "t": null)'
        )
    if rel is None:  # decimal time: relative to the first in place (the bits of raw - raw0)
        rel = raw if raw.flags.writeable else raw.copy()
        rel -= raw0
    del raw
    unit = units.get("t")
    if unit is not None and unit.startswith("?"):
        raise InputError(
            f"{text.name}: time unit {unit[1:]!r} of column {name!r} is not s, ms, us or ns; "
            "set it with " + units_hint("t")
        )
    median_step = None
    if unit is None:
        imulab_layout = text.names[channels["t"]] == "t" and any(
            f"{g}_x" in text.names for g in _SENSORS
        )
        median_step = median_step_of(rel)
        unit = _guess_time_unit(median_step, canonical=imulab_layout)
        if unit != "s":
            warnings.append(
                f"time column {name!r} has no unit: read as {unit} from its median step "
                f"{median_step:.6g}; override with " + units_hint("t")
            )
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


def check_rate(rate: float, what: str) -> None:
    """InputError unless ``rate`` (Hz) is finite and in [MIN_RATE_HZ, MAX_RATE_HZ]."""
    if not (math.isfinite(rate) and MIN_RATE_HZ <= rate <= MAX_RATE_HZ):
        raise InputError(
            f"{what} must be a number of Hz in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], got {rate:g}; "
            "if the time column is not in seconds, set its unit with " + units_hint("t")
        )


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


def _check_finite(text: Text, values: np.ndarray, cols: list[str]) -> None:
    """InputError naming the first NaN / inf cell of values (n, k); checked in blocks."""
    starts = range(0, values.shape[0], _BLOCK_ROWS)
    bad = [i for i in starts if not np.isfinite(values[i : i + _BLOCK_ROWS]).all()]
    if not bad:
        return
    start = bad[0]
    rows, axes = np.nonzero(~np.isfinite(values[start : start + _BLOCK_ROWS]))
    row, axis = start + int(rows[0]), int(axes[0])
    what = "NaN or empty" if np.isnan(values[row, axis]) else "infinite"
    raise InputError(
        f"{text.name}: column {cols[axis]!r} is {what} at line {line_of(text, row)} "
        "(sensor columns must be finite)"
    )


def _gravity_free(column: str) -> bool:
    """True for a column of acceleration without gravity (phyphox "Linear Acceleration x",
    Android "linear_acceleration")."""
    key = re.sub(r"[^a-z]", "", column.lower())
    return key.startswith(("linearacceleration", "linearaccel", "useracceleration"))


def units_hint(group: str) -> str:
    """The options that set ``group``'s unit: CLI and API spellings."""
    known = {"t": "s|ms|us|ns", "acc": "m/s^2|g|mg", "gyr": "rad/s|deg/s", "mag": "uT|gauss|nT"}
    return f'--units {group}={known[group]} (API: mapping field "units": {{"{group}": "..."}})'


def _convert(
    text: Text,
    group: str,
    values: np.ndarray,
    unit: str | None,
    warnings: list[str],
    t: np.ndarray,
    acc_si: np.ndarray | None,
) -> tuple[np.ndarray, str]:
    """(values in SI, the source unit) for sensor ``group``; a unit the header does not give is
    decided from the data (:mod:`imulab.io.units`) and applied with a warning."""
    target = {"acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}[group]
    if unit is not None and unit.startswith("?"):
        if group == "mag":
            warnings.append(
                f"mag unit {unit[1:]!r} not recognized: values left as they are; set it with "
                + units_hint("mag")
            )
            return values, "unknown"
        known = ", ".join(UNIT_SCALE[group])
        raise InputError(
            f"{text.name}: {group} unit {unit[1:]!r} is not one of {known}; set it with "
            + units_hint(group)
        )
    if unit is None:
        unit = _decide(text, group, values, t, acc_si, warnings)
        if unit is None:
            return values, "unknown" if group == "mag" else target
    if unit == "unknown":
        return values, "unknown"
    scale = UNIT_SCALE[group][unit]
    if scale != 1.0:
        values *= scale  # build's own array: scaled in place (no second copy of a triad)
        warnings.append(f"{group} converted from {unit} to {target} (x {scale:.10g})")
    return values, unit


def _canonical(text: Text, group: str) -> bool:
    """The imulab / BROAD layout (acc_x, gyr_x, mag_x without a unit) is in SI and uT."""
    return f"{group}_x" in text.names or text.unit_comments.get(group) is not None


def _decide(
    text: Text,
    group: str,
    values: np.ndarray,
    t: np.ndarray,
    acc_si: np.ndarray | None,
    warnings: list[str],
) -> str | None:
    """The unit of a sensor whose header names none, from the data; None when undecided."""
    target = {"acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}[group]
    rate = 1.0 / float(np.median(np.diff(t))) if t.size > 1 else 1.0
    canonical = _canonical(text, group)
    if group == "mag" and canonical:
        return "uT"
    with np.errstate(over="ignore", invalid="ignore"):
        if group == "acc":
            decision = units.decide_acc(values, rate)
        elif group == "gyr":
            vote = units.CANONICAL_VOTE if canonical else units.TILT_VOTE
            decision = units.decide_gyr(values, acc_si, t, vote)
        else:
            decision = units.decide_mag(values, rate)
    if decision.unit is None:
        if group == "gyr" and canonical:
            return None
        read = "values left as they are" if group == "mag" else f"read as {target}"
        warnings.append(
            f"cannot tell the {_WORDS[group]}'s unit: {decision.why}; {read}; set it with "
            + units_hint(group)
        )
        return None
    if decision.unit != target or group == "mag":
        warnings.append(
            f"{group} has no unit in the header: read as {decision.unit} because "
            f"{decision.why}; override with {units_hint(group)}"
        )
    return decision.unit


_WORDS = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}


def _quaternion(
    text: Text,
    q: np.ndarray,
    cols: list[str],
    src_mapping: dict[str, str],
    warnings: list[str],
) -> np.ndarray | None:
    """The reference (n, 4) wxyz from the columns ``cols`` read into ``q`` (changed in place):
    all-zero rows NaN (missing), renormalized; None when the columns hold no quaternion."""
    finite = all(bool(np.isfinite(b).all()) for b in _blocks(q))  # usual: no NaN/inf checks
    inf = None if finite else np.isinf(q)
    if inf is not None and inf.any():
        rows, axes = np.nonzero(inf)
        raise InputError(
            f"{text.name}: column {cols[int(axes[0])]!r} is infinite at line "
            f"{line_of(text, int(rows[0]))}"
        )
    zero = np.concatenate([np.all(b == 0.0, axis=1) for b in _blocks(q)])
    nan = None if finite else np.isnan(q)
    partial = np.zeros(0, bool) if nan is None else nan.any(axis=1) & ~nan.all(axis=1)
    if partial.any():
        row = int(np.flatnonzero(partial)[0])
        raise InputError(
            f"{text.name}: quaternion row at line {line_of(text, row)} is partly NaN "
            f"({', '.join(cols)} must be all numbers or all NaN)"
        )
    missing = zero if nan is None else zero | nan[:, 0]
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
    worst, worst_dev, worst_norm = _farthest_from_one(q)
    if worst_dev > QUAT_NORM_TOL:
        raise InputError(
            f"{text.name}: quaternion columns {', '.join(cols)} are not unit norm "
            f"(|q| = {worst_norm:.6g} at line {line_of(text, worst)})"
        )
    if worst_dev > 1e-6:
        for block in _blocks(q):
            block /= np.linalg.norm(block, axis=1)[:, None]
        warnings.append(f"quaternions renormalized (largest | |q| - 1 | was {worst_dev:.2g})")
    n_missing = int(missing.sum())
    if n_missing:
        warnings.append(f"reference quaternion missing (NaN) in {n_missing} of {q.shape[0]} rows")
    return np.ascontiguousarray(q)


_BLOCK_ROWS = 1 << 20  # rows a whole-log check takes at a time (its temporaries stay small)


def _blocks(values: np.ndarray) -> list[np.ndarray]:
    """``values`` as views of ``_BLOCK_ROWS`` rows."""
    return [values[i : i + _BLOCK_ROWS] for i in range(0, max(values.shape[0], 1), _BLOCK_ROWS)]


def _farthest_from_one(q: np.ndarray) -> tuple[int, float, float]:
    """(first row, | |q| - 1 |, |q|) of the row of q (n, 4) whose norm is farthest from 1, NaN
    rows skipped ((-1, -1, NaN): none); norms computed a block of rows at a time."""
    worst, worst_dev, worst_norm = -1, -1.0, math.nan
    for start in range(0, q.shape[0], _BLOCK_ROWS):
        norm = np.linalg.norm(q[start : start + _BLOCK_ROWS], axis=1)
        dev = np.abs(norm - 1.0)
        if np.isnan(dev).all():
            continue
        j = int(np.nanargmax(dev))
        if dev[j] > worst_dev:
            worst, worst_dev, worst_norm = start + j, float(dev[j]), float(norm[j])
    return worst, worst_dev, worst_norm


#: Most still samples the quaternion-order check looks at (evenly spread over the log).
ORDER_CHECK_SAMPLES = 200_000


def _gravity_up(q: np.ndarray, acc: np.ndarray, still: np.ndarray) -> float:
    """Median earth-frame up component of the unit specific force rotated by q (wxyz, sensor
    to earth) over the ``still`` samples: about +1 when q follows this project's convention."""
    a = acc[still] / np.linalg.norm(acc[still], axis=1, keepdims=True)
    return float(np.median(qrotate(q[still], a)[:, 2]))


def _still_rows(q: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """(n,) bool: rows with a finite quaternion q (n, 4) where |acc| (n, 3) m/s^2 is within
    3 % of gravity; computed in blocks of rows (no (n,) float temporaries)."""
    still = np.empty(q.shape[0], dtype=bool)
    for start in range(0, q.shape[0], _BLOCK_ROWS):
        rows = slice(start, start + _BLOCK_ROWS)
        norm = np.linalg.norm(acc[rows], axis=1)
        still[rows] = np.isfinite(q[rows]).all(axis=1) & (np.abs(norm - GRAVITY) < 0.03 * GRAVITY)
    return still


def _check_quaternion_order(
    q: np.ndarray, acc: np.ndarray, warnings: list[str], meta: dict[str, Any]
) -> np.ndarray:
    """Detect a reference written x, y, z, w under w, x, y, z headers, and reorder it.

    At (near) rest the specific force rotated into the earth frame points up (ENU). Where that
    fails in the stated order but holds with the columns read as x, y, z, w, the columns are
    reordered with a warning; where it fails both ways, a warning says the reference does not
    line up with the accelerometer (another earth frame, or earth-to-sensor quaternions).
    """
    still = _still_rows(q, acc)
    count = int(still.sum())
    if count < 50:
        return q
    if count > ORDER_CHECK_SAMPLES:  # a median of the up component: a spread sample is enough
        picked = np.flatnonzero(still)[:: -(-count // ORDER_CHECK_SAMPLES)]
        still = np.zeros_like(still)
        still[picked] = True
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
    for body_frd, what in ((False, "body -> NED"), (True, "FRD body -> NED")):
        converted = ned_quaternion_to_enu(q, body_frd=body_frd)
        if _gravity_up(converted, acc, still) > 0.98:
            meta["frame"] = "ned"
            warnings.append(
                f"the reference lines up gravity with the accelerometer at rest only as {what} "
                f"quaternions (median up component {as_given:+.2f} as ENU): converted to ENU; "
                'override with --frame enu|ned (API: mapping field "frame")'
            )
            return converted
    warnings.append(
        f"the reference does not line up gravity with the accelerometer at rest (median up "
        f"component {as_given:+.2f}, +1 expected, nor as NED): its quaternions may rotate "
        "earth to sensor; errors against it are not meaningful"
    )
    return q


def _movement(text: Text, column: pa.ChunkedArray, name: str) -> np.ndarray:
    """The (n,) bool mask from a text column of 0/1 (or 0.0/1.0, true/false, yes/no)."""
    plain = set(pc.unique(column).to_pylist()) <= {"0", "1"}  # the usual case: no rewriting
    cells = column if plain else pc.utf8_lower(pc.utf8_trim_whitespace(column))
    true = pc.is_in(cells, value_set=pa.array(["1", "1.0", "true", "yes"]))
    false = pc.is_in(cells, value_set=pa.array(["0", "0.0", "false", "no"]))
    first_bad = pc.index(pc.or_(true, false), False).as_py()
    if first_bad >= 0:
        cell = str(column[first_bad].as_py()).strip()
        raise InputError(
            f"{text.name}: column {name!r} must be 0 or 1, not {cell[:20]!r} at line "
            f"{line_of(text, first_bad)}"
        )
    return (
        np.concatenate([np.asarray(c, dtype=bool) for c in true.chunks])
        if true.num_chunks
        else np.zeros(0, bool)
    )


#: Share of samples equal to the one before above which a channel counts as held.
HELD_SHARE = 0.5
#: Fewest distinct updates a held channel needs (else it is left as it is).
HELD_MIN_UPDATES = 20


def held_updates(values: np.ndarray) -> np.ndarray | None:
    """Sample indices (ascending, from 0) where a held channel takes a new value, or None.

    A channel is held when more than ``HELD_SHARE`` of its (n, 3) samples repeat the sample
    before on all three axes (a slower sensor written at the IMU rate) and it still updates at
    least ``HELD_MIN_UPDATES`` times.
    """
    if values.shape[0] < 3:
        return None
    first = values[1:, 0] == values[:-1, 0]  # a repeat repeats the x axis: an exact bound first
    if float(first.mean()) <= HELD_SHARE:
        return None
    same = np.all(values[1:] == values[:-1], axis=1)
    if float(same.mean()) <= HELD_SHARE:
        return None
    idx = np.concatenate(([0], np.flatnonzero(~same) + 1))
    return idx if idx.size >= HELD_MIN_UPDATES else None


def finish(
    log: ImuLog, mapping: Mapping[str, Any] | None, format_name: str | None = None
) -> ImuLog:
    """The steps every format shares once it has a log: held channels, the earth frame.

    ``format_name`` names the format in ``meta["format"]`` unless the format set it.
    ``mapping["frame"] == "ned"`` (``--frame ned``) converts sensors (FRD -> FLU) and the
    reference (body -> NED to body -> ENU) with :func:`imulab.core.frames.ned_log_to_enu`.
    """
    if log.meta.get("finished"):  # idempotent: a format's read may have run it already
        return log
    warnings = list(log.warnings)
    meta = {"format": format_name or "csv", "frame": "enu", **log.meta, "finished": True}
    changes: dict[str, Any] = {}
    frame = (mapping or {}).get("frame")
    if frame is not None:
        changes.update(_frame_override(log, str(frame).lower(), meta, warnings))
    q_ref, acc = changes.get("q_ref", log.q_ref), changes.get("acc", log.acc)
    if q_ref is not None and acc is not None and frame is None:
        changes["q_ref"] = _check_quaternion_order(q_ref, acc, warnings, meta)
    for group in ("acc", "gyr"):
        values = changes.get(group, log.sensor(group))
        note = motion.never_rests(group, values, log.rate) if values is not None else None
        if note is not None:
            warnings.append(note)
    updates = dict(log.updates)
    for group in log.sensors():
        if group in updates:
            continue
        idx = held_updates(log.sensor(group))  # type: ignore[arg-type]
        if idx is None:
            continue
        updates[group] = idx
        span = float(log.t[idx[-1]] - log.t[idx[0]])
        rate = (idx.size - 1) / span if span > 0 else float("nan")
        warnings.append(
            f"{group} holds its value between updates: {idx.size} updates in {log.n} samples "
            f"(about {rate:.4g} Hz); its Allan deviation and noise fit use its own updates"
        )
    return replace(log, warnings=tuple(warnings), meta=meta, updates=updates, **changes)


def _frame_override(
    log: ImuLog, frame: str, meta: dict[str, Any], warnings: list[str]
) -> dict[str, Any]:
    if frame not in ("enu", "ned"):
        raise InputError(f"--frame / mapping frame must be enu or ned, not {frame!r}")
    if frame == "enu" or meta.get("frame") == "ned":  # already converted by the format
        return {}
    meta["frame"] = "ned"
    acc, gyr, mag, q = ned_log_to_enu(log.acc, log.gyr, log.mag, log.q_ref, body_frd=True)
    warnings.append(
        "--frame ned: sensors converted FRD -> FLU (x, -y, -z) and the reference NED -> ENU"
    )
    return {"acc": acc, "gyr": gyr, "mag": mag, "q_ref": q}
