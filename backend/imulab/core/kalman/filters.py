"""The random-walk and constant-velocity Kalman filters and the RTS smoother, over the C core.

Every axis is an independent scalar filter running in C (csrc/src/kf.c). Long logs are filtered
in chunks of about a million rows carrying the state, so a ``progress`` callback can report and
cancel; the result is bit-identical to one call.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from imulab import _core
from imulab.core.kalman.checks import (
    ProgressCallback,
    _check_finite,
    _check_fs,
    _check_model,
    _per_axis,
    _report,
    _samples_2d,
)
from imulab.core.kalman.steady import summary
from imulab.errors import InputError

Model = Literal["random-walk", "constant-velocity"]

#: Rows per C call on the chunked path (about 24 MB of float64 for a triad).
CHUNK_ROWS = 1_000_000


@dataclass(frozen=True)
class KalmanResult:
    """Filtered (or smoothed) samples and the steady state of the filter that made them.

    Attributes:
        x: (n, k) estimate, in the unit of the samples.
        p: (n, k) its variance (position variance for the constant-velocity model), unit^2.
        q: (k,) process noise: variance per step (unit^2) for "random-walk", white-acceleration
            spectral density (unit^2/s^3) for "constant-velocity".
        r: (k,) measurement noise variance, unit^2.
        model: "random-walk" or "constant-velocity".
        k_ss: (k,) steady-state gain on the measurement (the position gain for
            "constant-velocity").
        cutoff_hz: (k,) -3 dB frequency of the steady-state filter, Hz (inf when the response
            never drops 3 dB below Nyquist).
        lag_samples: (k,) steady-state lag in samples: (1 - K) / K for the random walk (the
            exponential average's delay), 0 for constant velocity (it tracks ramps).
        smoothed: True for the output of :func:`rts_smooth`.
        v: (n, k) velocity estimate, unit/s, for "constant-velocity"; None otherwise.
    """

    x: np.ndarray
    p: np.ndarray
    q: np.ndarray
    r: np.ndarray
    model: str
    k_ss: np.ndarray
    cutoff_hz: np.ndarray
    lag_samples: np.ndarray
    smoothed: bool = False
    v: np.ndarray | None = None


def _chunks(n: int, chunk_rows: int) -> list[tuple[int, int]]:
    step = max(int(chunk_rows), 1)
    return [(a, min(a + step, n)) for a in range(0, n, step)]


def _run_random_walk(
    y: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    x0: np.ndarray | None,
    p0: np.ndarray,
    progress: ProgressCallback | None,
    span: tuple[float, float],
    chunk_rows: int,
) -> tuple[np.ndarray, np.ndarray]:
    n, k = y.shape
    out_x = np.empty((n, k))
    out_p = np.empty((n, k))
    state = np.zeros((2, k))
    initialised = x0 is not None
    if x0 is not None:
        state[0], state[1] = x0, p0
    try:
        for a, b in _chunks(n, chunk_rows):
            _core.kf_rw_run(y[a:b], q, r, p0, state, initialised, out_x[a:b], out_p[a:b])
            initialised = True
            _report(progress, span[0] + (span[1] - span[0]) * b / n)
    except ValueError:
        _check_finite(y)  # the C filter stops on a non-finite sample: say where it is
        raise
    return out_x, out_p


def _run_constant_velocity(
    y: np.ndarray,
    fs: float,
    q: np.ndarray,
    r: np.ndarray,
    x0: np.ndarray | None,
    p0: np.ndarray,
    progress: ProgressCallback | None,
    span: tuple[float, float],
    chunk_rows: int,
    full: bool,
) -> list[np.ndarray]:
    """[x, v, pxx] and, when ``full`` (the smoother needs them), [pxv, pvv]: (n, k) each."""
    n, k = y.shape
    outs = [np.empty((n, k)) for _ in range(5 if full else 3)]
    # Velocity prior: the variance of a two-point difference, 2 r fs^2.
    p0v = np.ascontiguousarray(2.0 * r * fs * fs)
    state = np.zeros((5, k))
    initialised = x0 is not None
    if x0 is not None:
        state[0], state[2], state[4] = x0, p0, p0v
    try:
        for a, b in _chunks(n, chunk_rows):
            sl: list[np.ndarray | None] = [o[a:b] for o in outs]
            sl += [None] * (5 - len(sl))
            _core.kf_cv_run(y[a:b], 1.0 / fs, q, r, p0, p0v, state, initialised, *sl)
            initialised = True
            _report(progress, span[0] + (span[1] - span[0]) * b / n)
    except ValueError:
        _check_finite(y)
        raise
    return outs


def _prepare(
    samples: Any, fs: float, q: Any, r: Any, x0: Any, p0: Any, model: str
) -> tuple[np.ndarray, float, np.ndarray, np.ndarray, np.ndarray | None, np.ndarray]:
    model = _check_model(model)
    y = _samples_2d(samples, check_finite=False)
    fs = _check_fs(fs)
    k = y.shape[1]
    q_arr = _per_axis(q, k, "q", positive=False)
    r_arr = _per_axis(r, k, "r", positive=True)
    p0_arr = r_arr.copy() if p0 is None else _per_axis(p0, k, "p0", positive=False)
    x0_arr = None
    if x0 is not None:
        x0_arr = np.asarray(x0, dtype=np.float64).reshape(-1)
        if x0_arr.size == 1:
            x0_arr = np.full(k, float(x0_arr[0]))
        if x0_arr.shape != (k,) or not np.isfinite(x0_arr).all():
            raise InputError(f"x0: expected {k} finite values, got {np.asarray(x0).tolist()}")
    return y, fs, q_arr, r_arr, x0_arr, p0_arr


def kalman_filter(
    samples: Any,
    fs: float,
    q: Any,
    r: Any,
    x0: Any = None,
    p0: Any = None,
    model: Model = "random-walk",
    *,
    progress: ProgressCallback | None = None,
    chunk_rows: int = CHUNK_ROWS,
) -> KalmanResult:
    """Filter every column of ``samples`` with an independent scalar Kalman filter.

    Parameters
    ----------
    samples : (n, k) or (n,) array
        Samples in any unit, k <= 16 columns (a 1-d input is one column). Must be finite.
        Integers and float32 are widened exactly to float64.
    fs : float
        Sample rate, Hz.
    q : float, (k,) or diagonal (k, k)
        Process noise: variance per step, unit^2 ("random-walk"), or white-acceleration spectral
        density, unit^2/s^3 ("constant-velocity"). >= 0.
    r : float, (k,) or diagonal (k, k)
        Measurement noise variance, unit^2, > 0.
    x0 : float or (k,), optional
        Initial estimate. None (default): the first sample initialises the filter,
        x_0 = y_0, P_0 = p0, as in the thesis.
    p0 : float, (k,) or diagonal (k, k), optional
        Initial (position) variance, unit^2; default r (the variance of x_0 = y_0).
    model : "random-walk" or "constant-velocity"
    progress : callable, optional
        Called with the fraction done (0..1] after every chunk of ``chunk_rows`` rows; returning
        False stops the run with :class:`Cancelled`.
    chunk_rows : int
        Rows per C call (the result does not depend on it).

    Returns
    -------
    KalmanResult
    """
    y, fs, q_arr, r_arr, x0_arr, p0_arr = _prepare(samples, fs, q, r, x0, p0, model)
    k_ss, lag, cutoff = summary(q_arr, r_arr, fs, model)
    if model == "random-walk":
        x, p = _run_random_walk(y, q_arr, r_arr, x0_arr, p0_arr, progress, (0.0, 1.0), chunk_rows)
        return KalmanResult(x, p, q_arr, r_arr, model, k_ss, cutoff, lag)
    x, v, pxx = _run_constant_velocity(
        y, fs, q_arr, r_arr, x0_arr, p0_arr, progress, (0.0, 1.0), chunk_rows, full=False
    )
    return KalmanResult(x, pxx, q_arr, r_arr, model, k_ss, cutoff, lag, v=v)


def rts_smooth(
    samples: Any,
    fs: float,
    q: Any,
    r: Any,
    x0: Any = None,
    p0: Any = None,
    model: Model = "random-walk",
    *,
    progress: ProgressCallback | None = None,
    chunk_rows: int = CHUNK_ROWS,
) -> KalmanResult:
    """Rauch-Tung-Striebel smoothing: the filter forward, then a backward pass (zero lag).

    Same parameters as :func:`kalman_filter`. The backward pass is
    x_s,t = x_t + G_t (x_s,t+1 - x'_t+1) with G_t = P_t F' (P'_t+1)^-1 (G_t = P_t / (P_t + q)
    for the random walk); ``p`` of the result is the smoothed variance. Progress runs 0..0.5
    over the forward pass and 0.5..1 over the backward pass (in place, backwards in chunks
    overlapping by one row, bit-identical to one call).
    """
    y, fs, q_arr, r_arr, x0_arr, p0_arr = _prepare(samples, fs, q, r, x0, p0, model)
    k_ss, lag, cutoff = summary(q_arr, r_arr, fs, model)
    n = y.shape[0]
    bounds = _chunks(n, chunk_rows)[::-1]
    if model == "random-walk":
        x, p = _run_random_walk(y, q_arr, r_arr, x0_arr, p0_arr, progress, (0.0, 0.5), chunk_rows)
        for a, b in bounds:
            end = min(b + 1, n)  # include the already smoothed first row of the next chunk
            _core.kf_rw_smooth(x[a:end], p[a:end], q_arr, x[a:end], p[a:end])
            _report(progress, 0.5 + 0.5 * (n - a) / n)
        return KalmanResult(x, p, q_arr, r_arr, model, k_ss, cutoff, lag, smoothed=True)
    outs = _run_constant_velocity(
        y, fs, q_arr, r_arr, x0_arr, p0_arr, progress, (0.0, 0.5), chunk_rows, full=True
    )
    for a, b in bounds:
        end = min(b + 1, n)
        _core.kf_cv_smooth(1.0 / fs, q_arr, *[o[a:end] for o in outs])
        _report(progress, 0.5 + 0.5 * (n - a) / n)
    x, v, pxx, _, _ = outs
    return KalmanResult(x, pxx, q_arr, r_arr, model, k_ss, cutoff, lag, smoothed=True, v=v)
