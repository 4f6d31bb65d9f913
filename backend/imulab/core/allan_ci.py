"""Confidence bounds of the Allan deviation: the power-law noise type at every tau, the
equivalent degrees of freedom and the chi-squared interval.

The noise type comes from Riley's lag-1 autocorrelation method (W. Riley and C. Greenhall,
"Power law noise identification using the lag 1 autocorrelation", EFTF 2004), the edf from
Greenhall and Riley's algorithm (C. Greenhall and W. Riley, "Uncertainty of stability variances
based on finite differences", PTTI 2003), the one Stable32 uses, for the 68.3 % interval. Both
run in C for every tau at once (:func:`identify_noise_c`, :func:`edf_c`); their numpy versions
(:func:`identify_noise`, :func:`edf_greenhall`) are the C code's test oracles.
:mod:`imulab.core.allan` assembles them with the variance.
"""

from __future__ import annotations

import math
import threading
from functools import lru_cache

import numpy as np
from scipy.special import gammaincinv

from imulab import _core

#: Confidence level of lo / hi: 68.3 % (two-sided, 15.85 % in each tail), as Stable32.
CONFIDENCE = 0.683
_P_LO = 0.5 + CONFIDENCE / 2.0  # 0.8415: chi2 quantile giving the lower variance bound
_P_HI = 0.5 - CONFIDENCE / 2.0  # 0.1585
_P_BOTH = np.array([_P_LO, _P_HI])  # both quantiles in one ufunc call
#: Minimum number of (decimated) phase points for the lag-1 ACF noise identification.
NOISE_ID_MIN_POINTS = 30
#: At most this many decimated phase points enter the noise identification (the first ones):
#: rho's standard error is then <= 1 / sqrt(1e5) = 0.003, far inside its +-0.25 decision
#: bands, and a 1e7-sample log with a dense grid does not spend seconds on it.
NOISE_ID_MAX_POINTS = 100_000
#: Scratch buffers up to this many doubles (4 MiB) are kept per thread and reused: a fresh
#: buffer costs a page fault per 4 KiB page on first touch, as much as the 190,001-sample OADEV
#: itself; larger arrays get transparent huge pages from numpy and are allocated per call.
SCRATCH_MAX_DOUBLES = 1 << 19
#: Scratch of the noise identification: the decimated points of a group of taus (1 MiB).
NOISE_GROUP_DOUBLES = 1 << 17
#: Its size: never below NOISE_ID_MAX_POINTS, the most one tau keeps.
_NOISE_WORK_DOUBLES = max(NOISE_GROUP_DOUBLES, NOISE_ID_MAX_POINTS)


# --- noise identification (Riley's lag-1 ACF) -------------------------------------------------


def _detrend_quadratic(x: np.ndarray) -> np.ndarray:
    """x minus its least-squares quadratic in the sample index.

    With t = linspace(-1, 1, n) the odd moments vanish, so the normal equations split into the
    slope alone and a 2 x 2 system for the constant and the t^2 term.
    """
    n = x.size
    if n < 3:
        return np.asarray(x - x.mean())
    t = np.linspace(-1.0, 1.0, n)
    t2 = t * t
    s2 = float(t2.sum())
    s4 = float(t2 @ t2)
    b0 = float(x.sum())
    b1 = float(t @ x)
    b2 = float(t2 @ x)
    c1 = b1 / s2
    det = n * s4 - s2 * s2
    c0 = (b0 * s4 - s2 * b2) / det
    c2 = (n * b2 - s2 * b0) / det
    r = x - c0
    r -= c1 * t
    r -= c2 * t2
    return np.asarray(r)


def _lag1_acf(x: np.ndarray) -> float:
    """Lag-1 autocorrelation r1 = sum (x_i - mu)(x_{i+1} - mu) / sum (x_i - mu)^2 (Riley eq. 2)."""
    d = x - x.mean()
    den = float(d @ d)
    if den == 0.0:
        return 0.0
    return float(d[:-1] @ d[1:]) / den


def noise_id_lag1(phase: np.ndarray, m: int, dmax: int = 2) -> int | None:
    """Power-law noise exponent alpha at cluster size m by Riley's lag-1 ACF method.

    Parameters
    ----------
    phase : (n + 1,) float64
        Phase (integrated rate) samples.
    m : int
        Cluster size in samples; the phase is decimated by m.
    dmax : int
        Maximum number of differences (2 for the Allan variance).

    Returns
    -------
    alpha : int in -2..2, or None when fewer than 30 decimated points are left.
    """
    x = phase[: m * NOISE_ID_MAX_POINTS : m]
    if x.size < NOISE_ID_MIN_POINTS:
        return None
    x = _detrend_quadratic(x)  # frequency offset and drift
    d = 0
    while True:
        r1 = _lag1_acf(x)
        rho = r1 / (1.0 + r1) if r1 > -1.0 else -math.inf
        if rho < 0.25 or d >= dmax:
            alpha = int(-round(2.0 * rho) - 2 * d) + 2  # +2: phase data
            return int(min(max(alpha, -2), 2))
        x = np.diff(x)
        d += 1


def identify_noise(phase: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """alpha for every cluster size; where too few points remain, the nearest identified smaller
    tau's alpha is carried over (alpha 0 when nothing could be identified)."""
    alpha = np.zeros(m.size, dtype=np.int64)
    notes: list[str] = []
    last: int | None = None
    carried = 0
    for j, mj in enumerate(m):
        a = noise_id_lag1(phase, int(mj))
        if a is None:
            carried += 1
            a = last if last is not None else 0
        else:
            last = a
        alpha[j] = a
    if carried:
        if last is None:
            notes.append(
                f"noise type not identifiable (fewer than {NOISE_ID_MIN_POINTS} points): "
                "white rate noise (alpha 0) assumed for the confidence bounds"
            )
        else:
            notes.append(
                f"noise type at the {carried} longest taus (fewer than {NOISE_ID_MIN_POINTS} "
                "decimated points) carried over from the longest identified tau"
            )
    return alpha, notes


# --- equivalent degrees of freedom (Greenhall & Riley 2003) -----------------------------------

_J_MAX = 100
# Table 2 of Greenhall & Riley (d = 2 column): alpha -> (a0, a1)
_TABLE2_D2 = {2: (35.0 / 18.0, 1.0), 1: (790.0, 410.0), 0: (2.0 / 3.0, 1.0 / 3.0),
              -1: (0.852, 0.375), -2: (1.079, 0.368)}  # fmt: skip
# Table 3 (alpha = 1, d = 2): (b0, b1)
_TABLE3_D2 = (15.23, 12.0)


def _sw(t: np.ndarray, alpha: int) -> np.ndarray:
    """Eq. (7): the generalized autocovariance kernel of the phase for exponent alpha."""
    at = np.abs(t)
    with np.errstate(divide="ignore", invalid="ignore"):
        lg = np.where(at > 0, np.log(np.where(at > 0, at, 1.0)), 0.0)
    if alpha == 2:
        return -at
    if alpha == 1:
        return t**2 * lg
    if alpha == 0:
        return at**3
    if alpha == -1:
        return t**4 * lg
    if alpha == -2:
        return at**5
    if alpha == -3:
        return t**6 * lg
    if alpha == -4:
        return at**7
    raise ValueError(f"alpha {alpha} outside -4..2")


def _sx(t: np.ndarray, f: float, alpha: int) -> np.ndarray:
    """Eq. (8): sw filtered by the rate-averaging filter of length 1/F (F = inf: the limit)."""
    if math.isinf(f):
        return _sw(t, alpha + 2)
    return f * f * (2.0 * _sw(t, alpha) - _sw(t - 1.0 / f, alpha) - _sw(t + 1.0 / f, alpha))


def _sz(t: np.ndarray, f: float, alpha: int) -> np.ndarray:
    """Eq. (9) for d = 2 (second difference)."""
    return (
        6.0 * _sx(t, f, alpha)
        - 4.0 * _sx(t - 1.0, f, alpha)
        - 4.0 * _sx(t + 1.0, f, alpha)
        + _sx(t - 2.0, f, alpha)
        + _sx(t + 2.0, f, alpha)
    )


def _basic_sum(jj: float, mm: float, s: float, f: float, alpha: int) -> float:
    """Eq. (10): sz(0)^2 + (1 - J/M) sz(J/S)^2 + 2 sum_{j=1}^{J-1} (1 - j/M) sz(j/S)^2."""
    jn = int(jj)
    j = np.arange(1, jn, dtype=np.float64)
    first = float(_sz(np.array([0.0]), f, alpha)[0]) ** 2
    second = (1.0 - jj / mm) * float(_sz(np.array([jj / s]), f, alpha)[0]) ** 2
    third = float(np.sum(2.0 * (1.0 - j / mm) * _sz(j / s, f, alpha) ** 2)) if jn > 1 else 0.0
    return first + second + third


@lru_cache(maxsize=4096)
def edf_greenhall(alpha: int, m: int, n_phase: int, overlapping: bool = True) -> float:
    """Equivalent degrees of freedom of the (overlapping) Allan variance.

    Greenhall & Riley's algorithm (PTTI 2003, the one Stable32 uses), unmodified variance d = 2,
    filter factor F = m, stride S = m (overlapping) or 1.

    Parameters
    ----------
    alpha : int
        Noise exponent of S_y(f), -2..2.
    m : int
        Cluster size in samples.
    n_phase : int
        Number of phase points (rate samples + 1).
    overlapping : bool
        True for the overlapping estimator.

    Returns
    -------
    edf : float
    """
    d = 2
    f = float(m)
    s = float(m) if overlapping else 1.0
    big_l = m / f + m * d
    big_m = 1.0 + math.floor(s * (n_phase - big_l) / m)
    jj = float(min(big_m, (d + 1) * s))
    r = big_m / s
    if alpha <= 0:
        if jj <= _J_MAX:
            mp = float(m) if m * (d + 1) <= _J_MAX else math.inf
            sz0 = float(_sz(np.array([0.0]), mp, alpha)[0])
            inv = _basic_sum(jj, big_m, s, mp, alpha) / (sz0**2 * big_m)
        elif r > d + 1:
            a0, a1 = _TABLE2_D2[alpha]
            inv = (a0 - a1 / r) / r
        else:
            mp = _J_MAX / r
            sz0 = float(_sz(np.array([0.0]), math.inf, alpha)[0])
            inv = _basic_sum(_J_MAX, _J_MAX, mp, math.inf, alpha) / (sz0**2 * _J_MAX)
        return 1.0 / inv
    if alpha == 1 or math.ceil(r) <= d:
        # alpha = 2 with K = ceil(r) <= d (only the last one or two taus of a log) is computed
        # with the direct sum (eq. 10), valid for every alpha, whatever J (the J > J_max forms
        # below hold for alpha = 1 only).
        if jj <= _J_MAX or alpha == 2:
            sz0 = float(_sz(np.array([0.0]), float(m), alpha)[0])
            inv = _basic_sum(jj, big_m, s, float(m), alpha) / (sz0**2 * big_m)
        elif alpha == 1 and r > d + 1:
            a0, a1 = _TABLE2_D2[1]
            b0, b1 = _TABLE3_D2
            inv = (a0 - a1 / r) / ((b0 + b1 * math.log(m)) ** 2 * r)
        else:
            mp = _J_MAX / r
            b0, b1 = _TABLE3_D2
            inv = _basic_sum(_J_MAX, _J_MAX, mp, mp, 1) / ((b0 + b1 * math.log(m)) ** 2 * _J_MAX)
        return 1.0 / inv
    # alpha = 2, K > d
    a0 = math.comb(4 * d, 2 * d) / math.comb(2 * d, d) ** 2
    a1 = d / 2.0
    return 1.0 / ((a0 - a1 / r) / big_m)


def chi2_factors(edf: np.ndarray) -> np.ndarray:
    """(2, *edf.shape) variance factors of the 68.3 % bounds: edf / chi2.ppf(0.8415 | 0.1585, edf).

    chi2.ppf(p, edf) is 2 gammaincinv(edf / 2, p) (what scipy.stats.chi2 evaluates, bit for
    bit), called directly (both quantiles in one call) to skip the distribution framework's
    per-call overhead. They depend on the edf alone, so each thread of a two-core call computes
    those of its own taus.
    """
    return edf / (2.0 * gammaincinv(edf / 2.0, _P_BOTH.reshape((2,) + (1,) * np.ndim(edf))))


def chi2_bounds(
    avar: np.ndarray, edf: np.ndarray, factors: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """68.3 % bounds of the deviation: sqrt(AVAR edf / chi2.ppf(0.8415 | 0.1585, edf)), from the
    :func:`chi2_factors` of edf (computed here unless given)."""
    f = chi2_factors(edf) if factors is None else factors
    return np.sqrt(avar * f[0]), np.sqrt(avar * f[1])


# --- the same in C, for every tau at once (the facade's path) ---------------------------------


_scratch = threading.local()


def aligned_empty(size: int) -> np.ndarray:
    """An uninitialised float64 (size,) array starting on a 64-byte (cache-line) boundary.

    numpy's buffers start 16 bytes into a line, so half the kernels' 32-byte loads of x[k]
    would straddle two lines; aligned, only those of x[k + m] and x[k + 2 m] with m not a
    multiple of four do (the dense call's sums ~4 % faster, measured). The values do not depend
    on it (the kernels use unaligned loads).
    """
    raw = np.empty(size + 8)
    skip = (-raw.ctypes.data % 64) // 8
    return raw[skip : skip + size]


def _scratch_array(name: str, size: int) -> np.ndarray:
    """A float64 (size,) scratch array of this thread, cache-line aligned (:func:`aligned_empty`),
    reused across calls while it is at most SCRATCH_MAX_DOUBLES long (the caller must not keep
    it)."""
    if size > SCRATCH_MAX_DOUBLES:
        return aligned_empty(size)
    buf = getattr(_scratch, name, None)
    if buf is None or buf.size < size:
        buf = aligned_empty(max(size, 1 << 12))
        buf[:] = 0.0
        setattr(_scratch, name, buf)
    return np.asarray(buf[:size])


def identify_noise_c(phase: np.ndarray, m: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """:func:`identify_noise` with the lag-1 ACF of every tau in C (csrc imu_allan_noise_id).

    Parameters
    ----------
    phase : (n + 1,) float64, C-contiguous
        Phase of one axis [unit of the samples times samples].
    m : (n_tau,) int64
        Cluster sizes.

    Returns
    -------
    alpha : (n_tau,) int64, and the notes of :func:`identify_noise`.
    """
    return carry_over(raw_noise_id(phase, m))


def raw_noise_id(phase: np.ndarray, m: np.ndarray) -> np.ndarray:
    """alpha (n_tau,) float64 of the cluster sizes m (n_tau,) int64 from the phase (n + 1,)
    float64, NaN where fewer than NOISE_ID_MIN_POINTS points are left (before
    :func:`carry_over`). Reads the phase up to :func:`noise_id_last_point` of the largest m."""
    raw = np.empty(m.size)
    if m.size == 0:
        return raw
    # groups of taus of about 1 MiB of points: written and read back while still in cache
    work = _scratch_array("noise", _NOISE_WORK_DOUBLES)
    _core.allan_noise_id(
        phase, m.astype(np.float64), raw, NOISE_ID_MAX_POINTS, NOISE_ID_MIN_POINTS, work=work
    )
    return raw


def noise_id_last_point(n_phase: int, m: int) -> int:
    """Index of the last phase point the identification of cluster size m reads on a phase of
    n_phase points: (count - 1) m, count = min(ceil(n_phase / m), NOISE_ID_MAX_POINTS)."""
    return (min(-(-n_phase // m), NOISE_ID_MAX_POINTS) - 1) * m


def carry_over(raw: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """alpha (n_tau,) int64 from raw (float64, NaN = not identifiable): each NaN takes the
    nearest identified smaller tau's alpha (0 when none), as :func:`identify_noise`. Plain
    Python: on a few dozen taus a loop costs less than numpy's per-call overhead."""
    values = raw.tolist()
    missing = sum(v != v for v in values)  # v != v: NaN
    if missing == 0:
        return raw.astype(np.int64), []
    if missing == len(values):
        note = (
            f"noise type not identifiable (fewer than {NOISE_ID_MIN_POINTS} points): "
            "white rate noise (alpha 0) assumed for the confidence bounds"
        )
        return np.zeros(raw.size, dtype=np.int64), [note]
    alpha, last = [], 0
    for v in values:
        last = last if v != v else int(v)
        alpha.append(last)
    note = (
        f"noise type at the {missing} longest taus (fewer than {NOISE_ID_MIN_POINTS} "
        "decimated points) carried over from the longest identified tau"
    )
    return np.array(alpha, dtype=np.int64), [note]


def edf_c(alpha: np.ndarray, m: np.ndarray, n_phase: int) -> np.ndarray:
    """:func:`edf_greenhall` (overlapping) of every tau at once in C (csrc imu_allan_edf).

    alpha (n_tau,) int, m (n_tau,) int64, n_phase = n + 1 -> edf (n_tau,) float64.
    """
    out = np.empty(m.size)
    _core.allan_edf(alpha.astype(np.float64), m.astype(np.float64), int(n_phase), out)
    return out
