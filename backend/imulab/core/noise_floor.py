"""The white-noise floor of a signal from its second differences (robust to slow motion), and
the motion index built on it: how far a log's spread exceeds that floor (~1 at rest, >> 1 when
it moves), which says whether an Allan deviation characterizes the sensor or the motion."""

from __future__ import annotations

from typing import Any

import numpy as np


def second_difference_noise(samples: np.ndarray) -> np.ndarray:
    """White-noise variance per sample estimated from the second difference, robust to motion.

    For y = s + w with w white of variance sigma^2, the second difference d = y[i+1] - 2 y[i] +
    y[i-1] has variance 6 sigma^2 plus s'' dt^2 terms, which are small when the motion is slow
    next to the sample rate. The variance is taken from the median absolute deviation
    (1.4826 MAD)^2 so bursts of fast motion do not inflate it. This is the fallback of the
    noise-model preset when the Allan fit cannot identify white noise (a moving log, where the
    deviation at every tau is dominated by the motion).

    Parameters
    ----------
    samples : (n, k) float64 array, n >= 3, in the sensor's unit.

    Returns
    -------
    (k,) array: sigma^2 per axis, unit^2.
    """
    return _white_variance(np.diff(samples, n=2, axis=0))


def _white_variance(d2: np.ndarray) -> np.ndarray:
    """(k,) white-noise variance per sample from second differences d2 (m, k): the robust
    (1.4826 MAD)^2 of d2 over the 6 sigma^2 a second difference of white noise has."""
    d2 = np.asarray(d2, dtype=np.float64)
    # (k, m), one row per axis: always a copy (a transposed view of one column is already
    # contiguous, and the caller's d2 must stay as it was)
    rows = np.array(d2.reshape(d2.shape[0], -1).T, order="C", copy=True)
    rows -= _median_rows(rows)[:, None]
    np.abs(rows, out=rows)
    return np.asarray((1.4826 * _median_rows(rows)) ** 2 / 6.0).reshape(d2.shape[1:])


def _median_rows(rows: np.ndarray) -> np.ndarray:
    """``np.median(rows, axis=1)`` of rows (k, m), the same values, from one partition of the
    (k, m) array (numpy's median also partitions the largest value in for its NaN check: 4.3 ms
    against 15 ms a million values, measured); rows holding a NaN or inf go to numpy's median."""
    m = rows.shape[1]
    if m == 0 or not np.isfinite(rows).all():
        return np.asarray(np.median(rows, axis=1))
    half = m // 2
    part = np.partition(rows, half, axis=1)
    if m % 2:
        return np.asarray(part[:, half])
    return np.asarray((part[:, :half].max(axis=1) + part[:, half]) / 2.0)


#: ``motion_index`` above this means the log moves: its Allan deviation shows the motion.
MOTION_INDEX_LIMIT = 20.0
#: Samples beyond which ``motion_index`` takes its noise floor from blocks of
#: ``MOTION_BLOCK`` consecutive samples spread evenly over the log (this many in all), so a
#: log of millions of samples costs a few MB and a fraction of a second, not several copies.
MOTION_SAMPLES = 1 << 20
MOTION_BLOCK = 4096


def _spread_blocks(y: np.ndarray) -> list[np.ndarray]:
    """[y] when it has at most ``MOTION_SAMPLES`` rows, else blocks of it (views)."""
    n = y.shape[0]
    if n <= MOTION_SAMPLES:
        return [y]
    starts = np.linspace(0, n - MOTION_BLOCK, MOTION_SAMPLES // MOTION_BLOCK).astype(np.int64)
    return [y[s : s + MOTION_BLOCK] for s in starts]


def _blockwise_std(y: np.ndarray, block: int = 1 << 15) -> np.ndarray:
    """``y.std(axis=0)`` (population) of y (n, k) in two passes over blocks of rows (small
    temporaries), each block's column sums one BLAS matrix-vector product: numpy's sum over
    axis 0 of a narrow C-contiguous array is ~15x slower (20 M x 3 samples: 1.1 s -> 0.1 s).
    Blocks of 32,768 rows keep each block's deviations in cache between their three steps
    (5 M x 3 samples: 62 ms against 76 ms with blocks of 262,144)."""
    n = y.shape[0]
    ones = np.ones(min(block, n))
    total = np.zeros(y.shape[1])
    for i in range(0, n, block):
        part = y[i : i + block]
        total += ones[: part.shape[0]] @ part
    mean = total / n
    sq = np.zeros(y.shape[1])
    work = np.empty((ones.size, y.shape[1]))
    for i in range(0, n, block):
        part = y[i : i + block]
        dev = np.subtract(part, mean, out=work[: part.shape[0]])
        np.square(dev, out=dev)
        sq += ones[: dev.shape[0]] @ dev
    return np.asarray(np.sqrt(sq / n))


def motion_index(samples: Any) -> float:
    """How far a log's spread exceeds its white-noise floor: ~1 at rest, >> 1 when it moves.

    max over axes of std(y) / sigma_w, with sigma_w the motion-robust second-difference noise
    floor (:func:`second_difference_noise`). A static sensor's spread is its
    noise plus a slow bias wander (index of order 1 to a few); a moving one is dominated by the
    motion (index in the tens to thousands). The Allan deviation characterizes the sensor only
    at rest, so callers warn above :data:`MOTION_INDEX_LIMIT`.

    Parameters
    ----------
    samples : (n,) or (n, k) array, n >= 3, in the sensor's unit.

    Returns
    -------
    float, dimensionless (0 for a constant signal).
    """
    y = np.asarray(samples, dtype=np.float64)
    y = y.reshape(y.shape[0], -1)
    d2 = np.concatenate([np.diff(b, n=2, axis=0) for b in _spread_blocks(y)])
    floor = np.sqrt(_white_variance(d2))  # as second_difference_noise
    if not (floor > 0).all():
        # a coarsely quantized axis can have a zero median second difference: its RMS instead
        rms = np.sqrt(np.mean(d2**2, axis=0) / 6.0)
        floor = np.where(floor > 0, floor, rms)
    spread = _blockwise_std(y)
    with np.errstate(divide="ignore", invalid="ignore"):
        ratio = np.where(floor > 0, spread / floor, np.where(spread > 0, np.inf, 0.0))
    return float(np.max(ratio))


def motion_note(samples: Any) -> str | None:
    """A one-line warning when ``samples`` move (see :func:`motion_index`), else None."""
    index = motion_index(samples)
    if index <= MOTION_INDEX_LIMIT:
        return None
    return (
        f"this log moves (spread {index:.0f}x the noise floor): the Allan deviation shows the "
        "motion as well as the noise; characterize the sensor on a static recording"
    )
