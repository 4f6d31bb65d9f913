"""The reference quaternion of a parsed log: read (all-zero rows missing, unit norm checked,
renormalized) and its component order and earth frame checked against the accelerometer at
rest. Whole-log passes run in blocks of :data:`~imulab.io.parsed_columns.BLOCK_ROWS` rows.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from imulab.core.frames import ned_quaternion_to_enu
from imulab.core.quaternion import qrotate
from imulab.core.rows import row_norms, rows_finite, rows_zero
from imulab.core.units import GRAVITY
from imulab.errors import InputError
from imulab.io import parsed_columns
from imulab.io.textread import Text, line_of

#: Largest deviation of |q| from 1 accepted (then rows are renormalized).
QUAT_NORM_TOL = 1e-2


def read_quaternion(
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
    zero = np.concatenate([rows_zero(b) for b in _blocks(q)])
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
            block /= row_norms(block)[:, None]
        warnings.append(f"quaternions renormalized (largest | |q| - 1 | was {worst_dev:.2g})")
    n_missing = int(missing.sum())
    if n_missing:
        warnings.append(f"reference quaternion missing (NaN) in {n_missing} of {q.shape[0]} rows")
    return np.ascontiguousarray(q)


def _blocks(values: np.ndarray) -> list[np.ndarray]:
    """``values`` as views of ``BLOCK_ROWS`` rows."""
    return [
        values[i : i + parsed_columns.BLOCK_ROWS]
        for i in range(0, max(values.shape[0], 1), parsed_columns.BLOCK_ROWS)
    ]


def _farthest_from_one(q: np.ndarray) -> tuple[int, float, float]:
    """(first row, | |q| - 1 |, |q|) of the row of q (n, 4) whose norm is farthest from 1, NaN
    rows skipped ((-1, -1, NaN): none); norms computed a block of rows at a time."""
    worst, worst_dev, worst_norm = -1, -1.0, math.nan
    for start in range(0, q.shape[0], parsed_columns.BLOCK_ROWS):
        norm = row_norms(q[start : start + parsed_columns.BLOCK_ROWS])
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
    a = acc[still]
    a /= row_norms(a)[:, None]
    return float(np.median(qrotate(q[still], a)[:, 2]))


def _still_rows(q: np.ndarray, acc: np.ndarray) -> np.ndarray:
    """(n,) bool: rows with a finite quaternion q (n, 4) where |acc| (n, 3) m/s^2 is within
    3 % of gravity; computed in blocks of rows (no (n,) float temporaries)."""
    still = np.empty(q.shape[0], dtype=bool)
    for start in range(0, q.shape[0], parsed_columns.BLOCK_ROWS):
        rows = slice(start, start + parsed_columns.BLOCK_ROWS)
        norm = row_norms(acc[rows])
        still[rows] = rows_finite(q[rows]) & (np.abs(norm - GRAVITY) < 0.03 * GRAVITY)
    return still


def check_quaternion_order(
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
