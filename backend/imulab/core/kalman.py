"""Kalman filtering of IMU sensor triads (ALGORITHMS.md sections 4 and 5).

Two models, both with diagonal noise so that every axis is an independent scalar filter running
in C (``csrc/src/kf.c``):

``"random-walk"`` (the thesis's filter)
    x_t = x_{t-1} + w, y_t = x_t + v with Var(w) = q (unit^2 per step), Var(v) = r (unit^2).
    The thesis writes it with 3 x 3 matrices A = C = I and diagonal Q, R, P0; the covariance then
    stays diagonal, so the scalar form is the thesis's filter exactly.
``"constant-velocity"``
    State [x, x_dot] per axis, white acceleration of spectral density q (unit^2/s^3, i.e.
    (unit/s^2)^2/Hz), Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]], measurement variance r. Tracks a
    ramp with zero steady-state lag.

The first sample initialises the filter (x_0 = y_0, P_0 = p0, the thesis's rule) unless ``x0``
is given. Long logs are filtered in chunks of about a million rows carrying the state, so a
``progress`` callback can report and cancel; the result is bit-identical to one call.

Tuning presets: :func:`thesis_tuning` (the thesis's own arithmetic, R = diag(sigma) and
Q = diag(sigma / sqrt(2 n - 1)) from the Allan deviation at tau0) and
:func:`noise_model_tuning` (R = white-noise variance per sample, Q from a cutoff frequency via
the steady-state gain). :func:`filter_log` applies them to every triad of an
:class:`~imulab.core.log.ImuLog`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

from imulab import _core
from imulab.core.log import SENSORS, ImuLog
from imulab.core.noise import second_difference_noise
from imulab.errors import InputError

Model = Literal["random-walk", "constant-velocity"]
MODELS = ("random-walk", "constant-velocity")
PRESETS = ("thesis", "noise-model", "none")

#: Rows per C call on the chunked path (about 24 MB of float64 for a triad).
CHUNK_ROWS = 1_000_000
#: Most columns one filter call takes (IMU_KF_MAX_AXES in csrc/include/imucore/kf.h).
MAX_AXES = 16
#: The thesis's state standard deviations for P0 = diag(d^2) (thesis section 2.5, step 4).
THESIS_STATE_STD = {"acc": 0.001, "gyr": 0.08, "mag": 0.09}
#: The thesis characterised each sensor on 90 % of its samples (9 of the 10 in its Table 1).
THESIS_FRACTION_NUM, THESIS_FRACTION_DEN = 9, 10
#: Default cutoff of the noise-model preset, Hz, capped at DEFAULT_CUTOFF_FRACTION * fs.
DEFAULT_CUTOFF_HZ = 20.0
DEFAULT_CUTOFF_FRACTION = 0.25
#: Largest steady-state gain with a -3 dB point below Nyquist: K^2 / (2 (1 - K)) <= 2.
_K_MAX_CUTOFF = 2.0 * math.sqrt(2.0) - 2.0

ProgressCallback = Callable[[float], Any]


class Cancelled(Exception):  # noqa: N818 (the name says what happened, like KeyboardInterrupt)
    """The ``progress`` callback returned False: the computation stopped early."""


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


@dataclass(frozen=True)
class Tuning:
    """Noise parameters for the random-walk filter of one sensor triad.

    Attributes:
        r: (k, k) diagonal measurement noise covariance, unit^2 (the thesis preset puts a
            deviation here: that is its arithmetic, ALGORITHMS.md section 4).
        q: (k, k) diagonal process noise covariance per step, unit^2.
        p0: (k, k) diagonal initial covariance, unit^2.
        preset: "thesis" or "noise-model".
        k_ss: (k,) steady-state gain, see :func:`steady_state`.
        lag_samples: (k,) steady-state lag, samples.
        cutoff_hz: (k,) -3 dB frequency, Hz.
    """

    r: np.ndarray
    q: np.ndarray
    p0: np.ndarray
    preset: str
    k_ss: np.ndarray
    lag_samples: np.ndarray
    cutoff_hz: np.ndarray


@dataclass(frozen=True)
class FilterRun:
    """The result of :func:`filter_log`.

    Attributes:
        log: the filtered log (same t, q_ref, movement; unfiltered sensors unchanged).
        params: {sensor: {"preset", "enabled", "model", "smoothed", "q", "r", "p0", "k_ss",
            "cutoff_hz", "lag_samples"}}, JSON-serialisable (lists of k floats, None where a value
            does not apply or is infinite).
    """

    log: ImuLog
    params: dict[str, dict[str, Any]]


# --------------------------------------------------------------------------- validation


def _samples_2d(samples: Any, name: str = "samples", check_finite: bool = True) -> np.ndarray:
    """(n, k) float64 C-contiguous copy-free view when possible; (n,) becomes (n, 1).

    ``check_finite=False`` leaves the NaN check to the C filter (it detects any non-finite
    sample at no cost; :func:`_nonfinite_error` then locates it for the message)."""
    arr = np.asarray(samples)
    if arr.dtype.kind not in "fiu":
        raise InputError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise InputError(f"{name}: expected shape (n, k), got {arr.shape}")
    n, k = arr.shape
    if n < 1:
        raise InputError(f"{name}: no samples")
    if not 1 <= k <= MAX_AXES:
        raise InputError(f"{name}: expected 1 to {MAX_AXES} columns, got {k}")
    # float32 and integers widen exactly to float64; nothing is ever narrowed.
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if check_finite:
        _check_finite(arr, name)
    return arr


def _check_finite(arr: np.ndarray, name: str = "samples") -> None:
    """InputError naming the first non-finite sample's row and column."""
    finite = np.isfinite(arr)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise InputError(
            f"{name}: non-finite value {arr[row, col]} at row {row}, column {col} "
            "(remove or interpolate NaN samples before filtering)"
        )


def _per_axis(value: Any, k: int, name: str, *, positive: bool) -> np.ndarray:
    """A scalar or (k,) parameter as a (k,) float64 array, checked for its domain."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 2 and arr.shape == (k, k):
        if np.count_nonzero(arr - np.diag(np.diag(arr))):
            raise InputError(f"{name}: only diagonal matrices are supported (axes independent)")
        arr = np.diag(arr)
    if arr.size == 1 and arr.ndim <= 1:
        arr = np.full(k, float(arr.reshape(-1)[0]))
    if arr.shape != (k,):
        raise InputError(f"{name}: expected a number or {k} values, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{name}: must be finite, got {arr.tolist()}")
    if positive and (arr <= 0).any():
        raise InputError(f"{name}: must be > 0, got {arr.tolist()}")
    if not positive and (arr < 0).any():
        raise InputError(f"{name}: must be >= 0, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


def _check_fs(fs: float) -> float:
    fs = float(fs)
    if not math.isfinite(fs) or fs <= 0:
        raise InputError(f"fs: sample rate must be a positive number of Hz, got {fs}")
    return fs


def _check_model(model: str) -> str:
    if model not in MODELS:
        raise InputError(f"model: expected one of {MODELS}, got {model!r}")
    return model


def _report(progress: ProgressCallback | None, fraction: float) -> None:
    if progress is not None and progress(min(max(fraction, 0.0), 1.0)) is False:
        raise Cancelled(f"cancelled at {100.0 * fraction:.0f} %")


def _chunks(n: int, chunk_rows: int) -> list[tuple[int, int]]:
    step = max(int(chunk_rows), 1)
    return [(a, min(a + step, n)) for a in range(0, n, step)]


# ---------------------------------------------------------------------- steady state


def steady_state(q: Any, r: Any, fs: float) -> tuple[Any, Any, Any]:
    """Steady state of the random-walk filter (ALGORITHMS.md section 5).

    With lambda = q / r, the steady-state gain is K = (sqrt(lambda^2 + 4 lambda) - lambda) / 2;
    the filter is then the exponential average x_t = x_{t-1} + K (y_t - x_{t-1}), whose lag is
    (1 - K) / K samples and whose -3 dB frequency is
    f_c = fs / (2 pi) arccos(1 - K^2 / (2 (1 - K))).

    Parameters
    ----------
    q : float or (k,) array
        Process noise variance per step, unit^2, >= 0.
    r : float or (k,) array
        Measurement noise variance, unit^2, > 0.
    fs : float
        Sample rate, Hz.

    Returns
    -------
    k_ss, lag_samples, cutoff_hz
        Floats for scalar inputs, else arrays. ``cutoff_hz`` is inf when K > 2 sqrt(2) - 2
        (the response stays above -3 dB up to Nyquist); ``lag_samples`` is inf when K = 0.
    """
    fs = _check_fs(fs)
    q_arr = np.asarray(q, dtype=np.float64)
    r_arr = np.asarray(r, dtype=np.float64)
    if (q_arr < 0).any() or not np.isfinite(q_arr).all():
        raise InputError(f"q: must be finite and >= 0, got {q_arr.tolist()}")
    if (r_arr <= 0).any() or not np.isfinite(r_arr).all():
        raise InputError(f"r: must be finite and > 0, got {r_arr.tolist()}")
    lam = q_arr / r_arr
    k_ss = (np.sqrt(lam * lam + 4.0 * lam) - lam) / 2.0
    with np.errstate(divide="ignore", invalid="ignore"):
        lag = np.where(k_ss > 0, (1.0 - k_ss) / k_ss, np.inf)
        arg = 1.0 - k_ss * k_ss / (2.0 * (1.0 - k_ss))
        cutoff = np.where(
            k_ss <= _K_MAX_CUTOFF,
            fs / (2.0 * np.pi) * np.arccos(np.clip(arg, -1.0, 1.0)),
            np.inf,
        )
    if k_ss.ndim == 0:
        return float(k_ss), float(lag), float(cutoff)
    return k_ss, lag, cutoff


def lambda_for_cutoff(cutoff_hz: Any, fs: float) -> Any:
    """The ratio lambda = q / r whose steady-state filter has its -3 dB point at ``cutoff_hz``.

    Inverse of :func:`steady_state`: with d = 1 - cos(2 pi f_c / fs), K = sqrt(d^2 + 2 d) - d
    and lambda = K^2 / (1 - K).

    Parameters
    ----------
    cutoff_hz : float or array
        -3 dB frequency, Hz, 0 < cutoff_hz <= fs / 2.
    fs : float
        Sample rate, Hz.
    """
    fs = _check_fs(fs)
    fc = np.asarray(cutoff_hz, dtype=np.float64)
    if not np.isfinite(fc).all() or (fc <= 0).any() or (fc > fs / 2).any():
        raise InputError(
            f"cutoff_hz: must be in (0, fs/2] = (0, {fs / 2:g}] Hz, "
            f"got {np.atleast_1d(fc).tolist()}"
        )
    d = 1.0 - np.cos(2.0 * np.pi * fc / fs)
    k_ss = np.sqrt(d * d + 2.0 * d) - d
    lam = k_ss * k_ss / (1.0 - k_ss)
    return float(lam) if lam.ndim == 0 else lam


def _cv_predicted_steady_state(q: np.ndarray, r: np.ndarray, dt: float) -> np.ndarray:
    """Steady predicted covariance P' (k, 2, 2) of the constant-velocity filter.

    Solves the filter's discrete algebraic Riccati equation
    P' = F P' F' - F P' H' (H P' H' + r)^-1 H P' F' + Q by the structure-preserving doubling
    algorithm (Chu, Fan and Lin, 2005), batched over the axes: quadratic convergence, about 15
    iterations where the plain recursion needs thousands of steps.
    """
    k = q.size
    f = np.array([[1.0, dt], [0.0, 1.0]])
    a = np.broadcast_to(f.T, (k, 2, 2)).copy()
    g = np.zeros((k, 2, 2))
    g[:, 0, 0] = 1.0 / r
    h = q[:, None, None] * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
    eye = np.eye(2)
    for _ in range(200):
        w = eye + g @ h
        w_a = np.linalg.solve(w, a)
        w_g = np.linalg.solve(w, g)
        a_t = np.swapaxes(a, 1, 2)
        h_next = h + a_t @ h @ w_a
        g = g + a @ w_g @ a_t
        a = a @ w_a
        converged = np.allclose(h_next, h, rtol=1e-15, atol=0.0)
        h = h_next
        if converged:
            break
    return h


def _cv_steady_state(q: np.ndarray, r: np.ndarray, fs: float) -> tuple[np.ndarray, np.ndarray]:
    """Position gain and -3 dB frequency of the steady-state constant-velocity filter.

    The gain follows from the steady predicted covariance (:func:`_cv_predicted_steady_state`),
    the -3 dB point from the steady-state transfer function H (I - (I - K H) F z^-1)^-1 K (a
    dense grid, then bisection).
    """
    from scipy.optimize import brentq

    k = q.size
    dt = 1.0 / fs
    pred = _cv_predicted_steady_state(q, r, dt)
    pa, pb = pred[:, 0, 0], pred[:, 0, 1]
    kx, kv = pa / (pa + r), pb / (pa + r)
    w = np.linspace(0.0, np.pi, 2049)[1:]
    cutoffs = np.full(k, np.inf)
    for j in range(k):
        if kx[j] <= 0.0:
            cutoffs[j] = 0.0
            continue

        def gain(om: np.ndarray | float, j: int = j) -> np.ndarray:
            z1 = np.exp(-1j * np.asarray(om))
            m00, m01, m10, m11 = 1.0 - kx[j], dt * (1.0 - kx[j]), -kv[j], 1.0 - dt * kv[j]
            det = (1.0 - m00 * z1) * (1.0 - m11 * z1) - m01 * m10 * z1 * z1
            return np.abs(((1.0 - m11 * z1) * kx[j] + m01 * z1 * kv[j]) / det)

        below = np.nonzero(gain(w) <= 1.0 / math.sqrt(2.0))[0]
        if below.size == 0:
            continue
        hi = float(w[below[0]])
        lo = float(w[below[0] - 1]) if below[0] > 0 else 1e-12
        om = brentq(lambda x, j=j: float(gain(x, j)) - 1.0 / math.sqrt(2.0), lo, hi, xtol=1e-15)
        cutoffs[j] = om * fs / (2.0 * np.pi)
    return kx, cutoffs


def _summary(
    q: np.ndarray, r: np.ndarray, fs: float, model: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if model == "random-walk":
        k_ss, lag, cutoff = steady_state(q, r, fs)
        return np.asarray(k_ss), np.asarray(lag), np.asarray(cutoff)
    k_ss, cutoff = _cv_steady_state(q, r, fs)
    return k_ss, np.zeros_like(k_ss), cutoff


# ------------------------------------------------------------------------- filtering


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
    k_ss, lag, cutoff = _summary(q_arr, r_arr, fs, model)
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
    k_ss, lag, cutoff = _summary(q_arr, r_arr, fs, model)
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


# ----------------------------------------------------------------------------- tuning


def thesis_sigma(samples: Any) -> tuple[np.ndarray, np.ndarray, int]:
    """The thesis's Allan figures: sigma and sigma_err per axis from 90 % of the samples.

    sigma is the overlapping Allan deviation at the shortest cluster (m = 1, tau = tau0) of the
    first n_used = floor(9 n / 10) samples, sqrt(sum (y_{i+1} - y_i)^2 / (2 (n_used - 1))) (which
    does not depend on fs), and sigma_err = sigma / sqrt(2 n_used - 1) (thesis section 2.5,
    step 3; ALGORITHMS.md section 4). On the thesis's Table 1 this gives the printed 0.170533,
    0.107733, 0.655225 and 0.041360, 0.026129, 0.158915 (the thesis truncates to 6 decimals).

    Returns
    -------
    sigma, sigma_err : (k,) arrays in the unit of the samples
    n_used : int
    """
    y = _samples_2d(samples)
    n_used = y.shape[0] * THESIS_FRACTION_NUM // THESIS_FRACTION_DEN
    if n_used < 2:
        raise InputError(
            f"samples: the thesis preset needs at least 3 samples (90 % of them >= 2), "
            f"got {y.shape[0]}"
        )
    d = np.diff(y[:n_used], axis=0)
    sigma = np.sqrt(np.sum(d * d, axis=0) / (2.0 * (n_used - 1)))
    sigma_err = sigma / math.sqrt(2.0 * n_used - 1.0)
    return sigma, sigma_err, n_used


def _tuning(r: np.ndarray, q: np.ndarray, p0: np.ndarray, preset: str, fs: float) -> Tuning:
    k_ss, lag, cutoff = steady_state(q, r, fs)
    return Tuning(
        r=np.diag(r),
        q=np.diag(q),
        p0=np.diag(p0),
        preset=preset,
        k_ss=np.asarray(k_ss),
        lag_samples=np.asarray(lag),
        cutoff_hz=np.asarray(cutoff),
    )


def thesis_tuning(samples: Any, fs: float, sensor: str) -> Tuning:
    """The thesis's tuning of one sensor triad ("thesis" preset, ALGORITHMS.md section 4).

    R = diag(sigma), Q = diag(sigma_err) from :func:`thesis_sigma`, P0 = diag(d^2) with the
    thesis's state deviation d = 0.001 (acc), 0.08 (gyr), 0.09 (mag). R holds a deviation, not a
    variance: that is the thesis's arithmetic, kept as is. Its consequence: lambda = Q / R =
    1 / sqrt(2 n_used - 1) on every axis, so the gain depends only on the log's length.

    Parameters
    ----------
    samples : (n, k) array
        The sensor's samples (n >= 3).
    fs : float
        Sample rate, Hz (only used for the reported cutoff).
    sensor : "acc", "gyr" or "mag"
    """
    if sensor not in THESIS_STATE_STD:
        raise InputError(f"sensor: expected one of {tuple(THESIS_STATE_STD)}, got {sensor!r}")
    fs = _check_fs(fs)
    sigma, sigma_err, _ = thesis_sigma(samples)
    if (sigma <= 0).any():
        raise InputError(f"{sensor}: a constant axis has zero Allan deviation; R would be 0")
    d = THESIS_STATE_STD[sensor]
    return _tuning(sigma, sigma_err, np.full(sigma.size, d * d), "thesis", fs)


def default_cutoff_hz(fs: float) -> float:
    """Default cutoff of the noise-model preset: min(20 Hz, fs / 4).

    20 Hz sits above the bandwidth of body and vehicle motion (mostly below 10 Hz), so the filter
    removes sensor noise without the attitude penalty ALGORITHMS.md section 4 measured for the
    thesis preset's 2.6 Hz low-pass; fs / 4 keeps it clear of Nyquist at low sample rates.
    """
    fs = _check_fs(fs)
    return min(DEFAULT_CUTOFF_HZ, DEFAULT_CUTOFF_FRACTION * fs)


def _axis_values(value: Any, k: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(k, float(arr))
    return arr


def noise_model_tuning(
    samples: Any,
    fs: float,
    cutoff_hz: float | None = None,
    lam: float | None = None,
    noise: Any = None,
) -> Tuning:
    """Tuning from the sensor's Allan noise model ("noise-model" preset, ALGORITHMS.md 5).

    R = N^2 fs + 3 Q_quant^2 fs^2 per axis (the white-noise and quantization variance of one
    sample, from :func:`imulab.core.noise.fit_noise` of the overlapping Allan deviation); the
    process noise is the user's knob: Q = lambda R with lambda from ``lam`` or from the requested
    -3 dB ``cutoff_hz`` (:func:`lambda_for_cutoff`; default :func:`default_cutoff_hz`).
    P0 = R (the variance of x_0 = y_0).

    The Allan fit describes the sensor only on a static log: on a moving one the motion dominates
    the deviation (and may be read as white noise, giving far too large an R). Fit a static
    recording of the same sensor and pass it as ``noise``. When the fit cannot identify white
    noise at all (typical of a moving log), R falls back to :func:`second_difference_noise`.

    Parameters
    ----------
    samples : (n, k) array
        The sensor's samples.
    fs : float
        Sample rate, Hz.
    cutoff_hz : float, optional
        Requested -3 dB frequency, Hz (0 < cutoff <= fs / 2). Ignored when ``lam`` is given.
    lam : float, optional
        Q / R directly (> 0).
    noise : NoiseParameters, optional
        A fit already made for these samples (skips the Allan analysis).
    """
    fs = _check_fs(fs)
    y = _samples_2d(samples)
    k = y.shape[1]
    if noise is None:
        from imulab.core.allan import allan_deviation
        from imulab.core.noise import fit_noise

        noise = fit_noise(allan_deviation(y, fs))
    white = _axis_values(noise.white, k)
    if white is None or white.shape != (k,) or not np.isfinite(white).all() or (white <= 0).any():
        r = second_difference_noise(y)
        if not (np.isfinite(r).all() and (r > 0).all()):
            raise InputError(
                "white noise not identifiable from this log and its samples do not vary at all; "
                "the noise-model preset needs it for R: give r"
            )
    else:
        quant = _axis_values(noise.quantization, k)
        r = white * white * fs
        if quant is not None:
            r = r + 3.0 * np.nan_to_num(quant) ** 2 * fs * fs
    if lam is not None:
        lam_arr = _per_axis(lam, k, "lam", positive=True)
    else:
        fc = default_cutoff_hz(fs) if cutoff_hz is None else cutoff_hz
        lam_arr = np.full(k, lambda_for_cutoff(fc, fs))
    return _tuning(r, lam_arr * r, r.copy(), "noise-model", fs)


# --------------------------------------------------------------------------- filter_log

_OVERRIDE_KEYS = {"q", "r", "cutoff_hz", "enabled"}


def _json_list(values: np.ndarray | None) -> list[float | None] | None:
    if values is None:
        return None
    return [float(v) if math.isfinite(float(v)) else None for v in np.asarray(values).ravel()]


def _sensor_params(
    sensor: str,
    samples: np.ndarray,
    fs: float,
    preset: str,
    cutoff_hz: float | None,
    override: Mapping[str, Any],
    own: tuple[Any, float] | None = None,
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """(q, r, p0) for one sensor, or None when it is left unfiltered. ``own``: a held
    channel's distinct samples and update rate (``ImuLog.own_samples``), for its noise fit."""
    unknown = set(override) - _OVERRIDE_KEYS
    if unknown:
        raise InputError(
            f"overrides[{sensor!r}]: unknown keys {sorted(unknown)}; "
            f"expected {sorted(_OVERRIDE_KEYS)}"
        )
    if not override.get("enabled", True):
        return None
    k = samples.shape[1]
    if "q" in override and "cutoff_hz" in override:
        raise InputError(f"overrides[{sensor!r}]: give q or cutoff_hz, not both")
    fc = override.get("cutoff_hz", cutoff_hz)
    if preset == "thesis":
        tuning = thesis_tuning(samples, fs, sensor)
        q, r, p0 = np.diag(tuning.q), np.diag(tuning.r), np.diag(tuning.p0)
    elif preset == "noise-model":
        if "r" in override:
            r = _per_axis(override["r"], k, f"overrides[{sensor!r}]['r']", positive=True)
        else:
            try:
                fit, fit_fs = own if own is not None else (samples, fs)
                r = np.diag(noise_model_tuning(fit, fit_fs, cutoff_hz=None if own else fc).r)
            except InputError as exc:
                raise InputError(f"{sensor}: {exc}") from None
        if fc is None:
            fc = default_cutoff_hz(fs)
        q, p0 = np.zeros(k), r.copy()
    else:
        if "r" not in override:
            return None
        if "q" not in override and fc is None:
            raise InputError(f"overrides[{sensor!r}]: preset 'none' needs q or cutoff_hz with r")
        r = _per_axis(override["r"], k, f"overrides[{sensor!r}]['r']", positive=True)
        q, p0 = np.zeros(k), r.copy()
    if "r" in override and preset == "thesis":
        r = _per_axis(override["r"], k, f"overrides[{sensor!r}]['r']", positive=True)
    if "q" in override:
        q = _per_axis(override["q"], k, f"overrides[{sensor!r}]['q']", positive=False)
    elif fc is not None:
        q = lambda_for_cutoff(float(fc), fs) * r
    return np.ascontiguousarray(q), np.ascontiguousarray(r), np.ascontiguousarray(p0)


def filter_log(
    log: ImuLog,
    preset: str = "thesis",
    cutoff_hz: float | None = None,
    smooth: bool = False,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
    *,
    progress: ProgressCallback | None = None,
) -> FilterRun:
    """Filter every sensor triad of a log with the random-walk Kalman filter.

    Parameters
    ----------
    log : ImuLog
    preset : "thesis", "noise-model" or "none"
        "thesis": :func:`thesis_tuning`; "noise-model": :func:`noise_model_tuning`; "none":
        only sensors whose overrides give r (and q or cutoff_hz) are filtered.
    cutoff_hz : float, optional
        -3 dB frequency, Hz, for every sensor: sets q = lambda(cutoff) r on top of the preset's r
        (for "noise-model" it is the preset's own cutoff).
    smooth : bool
        Run the RTS smoother (zero lag) instead of the forward filter only.
    overrides : {sensor: {"q": float | [k], "r": float | [k], "cutoff_hz": float,
        "enabled": bool}}, optional
        Per-sensor changes applied after the preset ("q" and "cutoff_hz" exclude each other).
    progress : callable, optional
        Fraction done over all sensors; returning False raises :class:`Cancelled`.

    Returns
    -------
    FilterRun
    """
    if preset not in PRESETS:
        raise InputError(f"preset: expected one of {PRESETS}, got {preset!r}")
    if not isinstance(log, ImuLog):
        raise InputError(f"log: expected an ImuLog, got {type(log).__name__}")
    overrides = dict(overrides or {})
    for name in overrides:
        if name not in SENSORS:
            raise InputError(f"overrides: unknown sensor {name!r}; expected one of {SENSORS}")
    fs = _check_fs(log.rate)
    present = log.sensors()
    if not present:
        raise InputError("log: no acc, gyr or mag samples to filter")
    params: dict[str, dict[str, Any]] = {}
    replaced: dict[str, Any] = {}
    run = rts_smooth if smooth else kalman_filter
    for idx, sensor in enumerate(present):
        samples = _samples_2d(log.sensor(sensor), name=sensor)
        own = log.own_samples(sensor) if sensor in log.updates else None  # a held channel
        chosen = _sensor_params(
            sensor, samples, fs, preset, cutoff_hz, overrides.get(sensor, {}), own
        )
        entry: dict[str, Any] = {
            "preset": preset,
            "enabled": chosen is not None,
            "model": "random-walk",
            "smoothed": bool(smooth and chosen),
        }
        if chosen is None:
            entry.update(dict.fromkeys(("q", "r", "p0", "k_ss", "cutoff_hz", "lag_samples")))
            params[sensor] = entry
            continue
        q, r, p0 = chosen
        span = (idx / len(present), (idx + 1) / len(present))

        def sub(fraction: float, span: tuple[float, float] = span) -> Any:
            return progress(span[0] + (span[1] - span[0]) * fraction) if progress else None

        result = run(samples, fs, q, r, p0=p0, progress=sub if progress else None)
        replaced[sensor] = result.x
        entry.update(
            q=_json_list(q),
            r=_json_list(r),
            p0=_json_list(p0),
            k_ss=_json_list(result.k_ss),
            cutoff_hz=_json_list(result.cutoff_hz),
            lag_samples=_json_list(result.lag_samples),
        )
        params[sensor] = entry
    return FilterRun(log=dataclasses.replace(log, **replaced), params=params)
