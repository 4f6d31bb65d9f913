"""Putting streams of different rates on one time base, shared by the multi-stream formats.

Integer time stamps (ns or us) in, index arrays or aligned rows out. The magnetometer is held
(sample and hold: no invented values, the noise analysis keeps the stream's own instants); the
reference attitude, which is only compared with, is interpolated.
"""

from __future__ import annotations

import numpy as np


def increasing(stamp: np.ndarray) -> np.ndarray:
    """(n,) bool mask of the stamps that exceed every earlier one (the first is kept)."""
    if stamp.size == 0:
        return np.zeros(0, dtype=bool)
    previous = np.maximum.accumulate(np.concatenate(([stamp[0] - 1], stamp[:-1])))
    return stamp > previous


def hold(t_from: np.ndarray, values: np.ndarray, t_to: np.ndarray) -> tuple[np.ndarray, int]:
    """Sample and hold ``values`` (m, k) stamped ``t_from`` (m,, increasing) onto ``t_to`` (n,).

    Each output row is the last value whose stamp is <= the target stamp; targets before the
    first stamp take the first value. Returns the (n, k) rows and how many targets precede it.
    """
    idx = np.searchsorted(t_from, t_to, side="right") - 1
    before = int(np.count_nonzero(idx < 0))
    return values[np.maximum(idx, 0)], before


def update_indices(t_from: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    """The (k,) int64 indices of ``t_to`` (n,) where :func:`hold` shows a new value of a stream
    stamped ``t_from`` (m,, increasing): 0, then every target whose held row differs from the
    one before (``ImuLog.updates``). Updates closer together than two targets count once."""
    idx = np.maximum(np.searchsorted(t_from, t_to, side="right") - 1, 0)
    changed = np.concatenate(([True], idx[1:] != idx[:-1])) if idx.size else idx.astype(bool)
    return np.flatnonzero(changed).astype(np.int64)


def interpolate_quaternions(t_from: np.ndarray, q: np.ndarray, t_to: np.ndarray) -> np.ndarray:
    """Normalized linear interpolation of unit quaternions (m, 4) at ``t_from`` onto ``t_to``.

    Consecutive quaternions are put in the same hemisphere first (q and -q are one attitude), so
    the result follows the shorter arc; between samples a few ms apart it equals slerp to within
    1e-6 rad. Rows outside [t_from[0], t_from[-1]] are NaN. Returns (n, 4) wxyz.
    """
    q = np.array(q, dtype=np.float64, copy=True)
    flip = np.cumsum(np.concatenate(([0], (np.sum(q[1:] * q[:-1], axis=1) < 0).astype(int))))
    q[flip % 2 == 1] *= -1.0
    x = np.asarray(t_from, dtype=np.float64)
    xt = np.asarray(t_to, dtype=np.float64)
    out = np.stack([np.interp(xt, x, q[:, i]) for i in range(4)], axis=1)
    out /= np.linalg.norm(out, axis=1, keepdims=True)
    out[(xt < x[0]) | (xt > x[-1])] = np.nan
    return out
