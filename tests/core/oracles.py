"""Slow, obviously correct numpy twins of the C core, for tests only.

Each twin follows the textbook formula with no tricks beyond extended precision, so a test can
compare the fast C result with it on random data. Sections are self-contained.
"""

from __future__ import annotations

import numpy as np

# --- Overlapping Allan variance (docs/algorithms.md) -------------------------------------


def overlapping_avar_reference(y: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Overlapping Allan variance of rate samples, straight from the phase formula.

    AVAR(m) = sum_{k=0}^{n-2m} (X_{k+2m} - 2 X_{k+m} + X_k)^2 / (2 m^2 (n - 2m + 1)) with
    X_k = sum_{i<k} (y_i - mean(y)) (NIST SP 1065 eq. 14 with x = tau0 X), evaluated in numpy
    long double (80-bit on x86) so it is an accuracy oracle for the float64 C code.

    Parameters
    ----------
    y : (n,) or (n, k) array
        Rate samples, any unit.
    m : (n_m,) array of int
        Cluster sizes in samples, 1 <= m <= (n - 1) / 2.

    Returns
    -------
    avar : (n_m,) or (n_m, k) float64
        Overlapping Allan variance in the squared unit of y.
    terms : (n_m,) int64
        Number of terms n - 2m + 1.
    """
    y_ld = np.asarray(y, dtype=np.longdouble)
    squeeze = y_ld.ndim == 1
    if squeeze:
        y_ld = y_ld[:, None]
    n = y_ld.shape[0]
    m_arr = np.asarray(m, dtype=np.int64)
    x = np.zeros((n + 1, y_ld.shape[1]), dtype=np.longdouble)
    x[1:] = np.cumsum(y_ld - y_ld.mean(axis=0), axis=0)
    avar = np.empty((m_arr.size, y_ld.shape[1]))
    terms = n - 2 * m_arr + 1
    for j, mj in enumerate(m_arr):
        if mj < 1 or terms[j] < 2:
            raise ValueError(f"m = {mj} out of range for n = {n}")
        d = x[2 * mj :] - 2 * x[mj:-mj] + x[: -2 * mj]
        avar[j] = (np.sum(d * d, axis=0) / (2 * np.longdouble(mj) ** 2 * terms[j])).astype(
            np.float64
        )
    return (avar[:, 0] if squeeze else avar), terms


# --- Linear Kalman filter and RTS smoother (docs/algorithms.md) -------------------


def kalman_reference(
    y: np.ndarray,
    f: np.ndarray,
    h: np.ndarray,
    q: np.ndarray,
    r: np.ndarray,
    p_init: np.ndarray,
    x_init: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Textbook linear Kalman filter in full matrix form, one sample at a time.

    predict x' = F x, P' = F P F' + Q; update K = P' H' (H P' H' + R)^-1, x = x' + K (y - H x'),
    P = (I - K H) P' (the thesis's equations, section 2 / docs/algorithms.md). When x_init
    is None the first sample initialises the state without an update: x_0 = H' y_0 (H selects
    states, so this puts y_0 in the measured states and 0 elsewhere) and P_0 = p_init.

    Parameters
    ----------
    y : (n, m) measurements.
    f : (d, d) transition; h : (m, d) measurement matrix (rows are unit vectors).
    q : (d, d) process noise; r : (m, m) measurement noise; p_init : (d, d) initial covariance.
    x_init : (d,) initial state, or None (first-sample initialisation).

    Returns
    -------
    x : (n, d) filtered states; p : (n, d, d) filtered covariances.
    """
    y = np.asarray(y, dtype=np.float64)
    n, d = y.shape[0], f.shape[0]
    xs = np.empty((n, d))
    ps = np.empty((n, d, d))
    eye = np.eye(d)
    start = 0
    if x_init is None:
        x = h.T @ y[0]
        p = np.array(p_init, dtype=np.float64)
        xs[0], ps[0] = x, p
        start = 1
    else:
        x = np.array(x_init, dtype=np.float64)
        p = np.array(p_init, dtype=np.float64)
    for i in range(start, n):
        x_pred = f @ x
        p_pred = f @ p @ f.T + q
        gain = p_pred @ h.T @ np.linalg.inv(h @ p_pred @ h.T + r)
        x = x_pred + gain @ (y[i] - h @ x_pred)
        p = (eye - gain @ h) @ p_pred
        xs[i], ps[i] = x, p
    return xs, ps


def rts_reference(
    xs: np.ndarray, ps: np.ndarray, f: np.ndarray, q: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Rauch-Tung-Striebel backward pass in full matrix form.

    G_t = P_t F' (F P_t F' + Q)^-1, x_s,t = x_t + G_t (x_s,t+1 - F x_t),
    P_s,t = P_t + G_t (P_s,t+1 - P'_t+1) G_t', starting from the last filtered row.

    Returns
    -------
    x : (n, d) smoothed states; p : (n, d, d) smoothed covariances.
    """
    n = xs.shape[0]
    x_s = np.array(xs, dtype=np.float64)
    p_s = np.array(ps, dtype=np.float64)
    for t in range(n - 2, -1, -1):
        p_pred = f @ ps[t] @ f.T + q
        gain = ps[t] @ f.T @ np.linalg.inv(p_pred)
        x_s[t] = xs[t] + gain @ (x_s[t + 1] - f @ xs[t])
        p_s[t] = ps[t] + gain @ (p_s[t + 1] - p_pred) @ gain.T
    return x_s, p_s


def random_walk_matrices(
    q: np.ndarray, r: np.ndarray, p0: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(F, H, Q, R, P0) of the thesis's filter for k axes: F = H = I, Q, R, P0 diagonal."""
    k = len(q)
    return np.eye(k), np.eye(k), np.diag(q), np.diag(r), np.diag(p0)


def constant_velocity_matrices(
    q: np.ndarray, r: np.ndarray, p0: np.ndarray, p0v: np.ndarray, dt: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(F, H, Q, R, P0) of k stacked constant-velocity axes, state [x_0, v_0, x_1, v_1, ...].

    Per axis F = [[1, dt], [0, 1]], H = [1, 0], Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]] (white
    acceleration of spectral density q), P0 = diag(p0, p0v).
    """
    k = len(q)
    f = np.zeros((2 * k, 2 * k))
    h = np.zeros((k, 2 * k))
    qm = np.zeros((2 * k, 2 * k))
    pm = np.zeros((2 * k, 2 * k))
    for j in range(k):
        s = slice(2 * j, 2 * j + 2)
        f[s, s] = [[1.0, dt], [0.0, 1.0]]
        h[j, 2 * j] = 1.0
        qm[s, s] = q[j] * np.array([[dt**3 / 3.0, dt**2 / 2.0], [dt**2 / 2.0, dt]])
        pm[s, s] = np.diag([p0[j], p0v[j]])
    return f, h, qm, np.diag(r), pm
