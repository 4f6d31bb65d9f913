"""Steady state of the Kalman filters: gain, lag and -3 dB frequency, and their inverse.

The random-walk filter settles to the exponential average x_t = x_{t-1} + K (y_t - x_{t-1}); its
gain, lag and cutoff are closed forms of lambda = q / r (:func:`steady_state`,
:func:`lambda_for_cutoff`). The constant-velocity filter's steady gain comes from its Riccati
equation, its cutoff from its transfer function (:func:`summary` dispatches on the model).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from scipy.optimize import brentq

from imulab.core.kalman.checks import _check_fs
from imulab.errors import InputError

#: Largest steady-state gain with a -3 dB point below Nyquist: K^2 / (2 (1 - K)) <= 2.
_K_MAX_CUTOFF = 2.0 * math.sqrt(2.0) - 2.0


def steady_state(q: Any, r: Any, fs: float) -> tuple[Any, Any, Any]:
    """Steady state of the random-walk filter (docs/algorithms.md, "Kalman filter").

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


def summary(
    q: np.ndarray, r: np.ndarray, fs: float, model: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    if model == "random-walk":
        k_ss, lag, cutoff = steady_state(q, r, fs)
        return np.asarray(k_ss), np.asarray(lag), np.asarray(cutoff)
    k_ss, cutoff = _cv_steady_state(q, r, fs)
    return k_ss, np.zeros_like(k_ss), cutoff
