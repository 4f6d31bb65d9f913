"""From parsed columns to an :class:`ImuLog`: time, units, quaternions, the movement mask."""

from __future__ import annotations

import re
from collections import Counter
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc

from imulab.core.frames import ned_log_to_enu
from imulab.core.log import ImuLog
from imulab.core.rows import rows_equal
from imulab.errors import InputError
from imulab.io import motion, parsed_columns, units
from imulab.io.columns import AXES, Q_KEYS, SENSORS, UNIT_SCALE
from imulab.io.parsed_columns import BuildInput, Parsed
from imulab.io.quaternion_checks import check_quaternion_order, read_quaternion
from imulab.io.textread import Text, line_of, unique
from imulab.io.timebase import GAP_STEPS, drop_repeats, gaps, read_time, step_stats, units_hint

#: Fewest samples a log may have.
MIN_SAMPLES = 10
#: Jitter (std of dt / median dt) above which the loader says so in the warnings.
JITTER_NOTE = 1e-3


def _sensors(
    src: BuildInput, src_mapping: dict[str, str], t: np.ndarray
) -> dict[str, tuple[np.ndarray | None, str | None]]:
    """Each triad -> (its (n, 3) float64 values in SI units, or None; their source unit): taken
    from the parsed columns one triad at a time, checked finite and converted. A linear
    acceleration (gravity removed) is not used as the accelerometer (it leaves
    ``src_mapping``)."""
    sensors: dict[str, tuple[np.ndarray | None, str | None]] = {}
    for group in SENSORS:
        sensors[group] = (None, None)
        if f"{group}_x" not in src.channels:
            continue
        cols = [src.column(f"{group}_{a}") for a in AXES]
        if group == "acc" and _linear_acceleration(src, src_mapping["acc_x"]):
            for a in AXES:
                src_mapping.pop(f"acc_{a}", None)
            src.holder.drop(cols)
            continue
        values = src.holder.take(cols)
        _check_finite(src.text, values, cols)
        values, unit = _convert(
            src.text, group, values, src.units.get(group), src.warnings, t, sensors["acc"][0]
        )
        sensors[group] = (np.ascontiguousarray(values), unit)
    return sensors


def _linear_acceleration(src: BuildInput, column: str) -> bool:
    """True (with a warning) when the accelerometer column found is a linear acceleration
    (gravity removed: no specific force, no inclination) and the user did not map it."""
    if not _gravity_free(column) or "acc_x" in (src.mapping or {}):
        return False
    src.warnings.append(
        f"{column!r}...: linear acceleration (gravity removed) is not a specific force: not "
        "used as the accelerometer (no inclination from it); map the acceleration with "
        "gravity with --map acc_x=COLUMN ..."
    )
    return True


def _timing_notes(t: np.ndarray, median_dt: float, warnings: list[str]) -> None:
    """Warnings for the log's gaps (steps over GAP_STEPS median steps: where, how long) and
    for jitter between them (std of dt over the median dt above JITTER_NOTE)."""
    count, longest, at, span = gaps(t, median_dt)
    below = GAP_STEPS * median_dt if count else None
    _, std_dt, dt_min, dt_max = step_stats(t, median_dt, below)
    jitter = std_dt / median_dt
    if jitter > JITTER_NOTE:
        warnings.append(
            f"timestamp jitter {100 * jitter:.2f} % (std of dt / median dt"
            f"{', between the gaps' if count else ''}); "
            f"dt from {dt_min * 1e3:.4g} to {dt_max * 1e3:.4g} ms"
        )
    if count:
        warnings.append(
            f"the time has {count} gap{'s' if count > 1 else ''} of more than {GAP_STEPS:g} "
            f"sample periods ({span:.4g} s in all), the longest {longest:.4g} s after "
            f"t = {t[at]:.6g} s: the Allan deviation and the filters take the samples as evenly "
            "spaced, across the gaps too; analyse the parts between them, or, if the samples "
            "are evenly spaced and the times wrong, pass --rate HZ --map t= (API: mapping "
            'fields "rate" and "t": null)'
        )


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
    src = BuildInput(text, holder, channels, names, units, mapping, warnings)
    column = None
    if "t" in channels:
        column = drop_repeats(src)

    t, t_unit, t0, median_dt = read_time(src, column)
    del column
    out_units: dict[str, str] = {"t": t_unit}
    sensors = _sensors(src, src_mapping, t)
    out_units.update({g: u for g, (_, u) in sensors.items() if u is not None})

    q_ref = None
    if "qw" in channels:
        cols = [src.column(k) for k in Q_KEYS]
        q_ref = read_quaternion(text, holder.take(cols), cols, src_mapping, warnings)
        if q_ref is None:
            for k in Q_KEYS:
                src_mapping.pop(k, None)

    movement = None
    if "movement" in channels:
        name = src.column("movement")
        movement = _movement(text, holder.table.column(name), text.names[channels["movement"]])
        holder.drop([name])

    _timing_notes(t, median_dt, warnings)
    log = ImuLog(
        t=t,
        acc=sensors["acc"][0],
        gyr=sensors["gyr"][0],
        mag=sensors["mag"][0],
        q_ref=q_ref,
        rate=1.0 / median_dt,
        movement=movement,
        units=out_units,
        mapping=src_mapping,
        warnings=tuple(warnings),
        source=text.name,
    )
    return log, t0


def _check_finite(text: Text, values: np.ndarray, cols: list[str]) -> None:
    """InputError naming the first NaN / inf cell of values (n, k); checked in blocks."""
    starts = range(0, values.shape[0], parsed_columns.BLOCK_ROWS)
    bad = [i for i in starts if not np.isfinite(values[i : i + parsed_columns.BLOCK_ROWS]).all()]
    if not bad:
        return
    start = bad[0]
    rows, axes = np.nonzero(~np.isfinite(values[start : start + parsed_columns.BLOCK_ROWS]))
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


def _movement(text: Text, column: pa.ChunkedArray, name: str) -> np.ndarray:
    """The (n,) bool mask from a text column of 0/1 (or 0.0/1.0, true/false, yes/no)."""
    true = pc.equal(column, "1")
    if not pc.all(pc.or_(true, pc.equal(column, "0"))).as_py():  # not the usual bare 0 / 1
        cells = pc.utf8_lower(pc.utf8_trim_whitespace(column))
        true = pc.is_in(cells, value_set=pa.array(["1", "1.0", "true", "yes"]))
        false = pc.is_in(cells, value_set=pa.array(["0", "0.0", "false", "no"]))
        first_bad = pc.index(pc.or_(true, false), False).as_py()
        if first_bad >= 0:
            cell = str(column[first_bad].as_py()).strip()
            raise InputError(
                f"{text.name}: column {name!r} must be 0 or 1, not {cell[:20]!r} at line "
                f"{line_of(text, first_bad)}"
            )
    if not true.num_chunks:
        return np.zeros(0, bool)
    return np.asarray(true.to_numpy(zero_copy_only=False), dtype=bool)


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
    same = rows_equal(values[1:], values[:-1])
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
        changes["q_ref"] = check_quaternion_order(q_ref, acc, warnings, meta)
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
