"""Overlapping Allan deviation of IMU rate signals with chi-squared confidence bounds.

The variance runs in C (csrc/src/allan.c, the phase / cumulative-sum form of IEEE Std 952 and
NIST SP 1065 eq. 14; docs/algorithms.md, "Allan deviation"), and so do the identification of the
power-law noise type at every tau (Riley's lag-1 autocorrelation method, W. Riley and
C. Greenhall, "Power law noise identification using the lag 1 autocorrelation", EFTF 2004) and
the equivalent degrees of freedom by Greenhall and Riley's algorithm (C. Greenhall and W. Riley,
"Uncertainty of stability variances based on finite differences", PTTI 2003), the one Stable32
uses, for the 68.3 % chi-squared interval. This module validates the input, builds the tau grid
and assembles the result; its numpy versions of the identification and the edf
(:func:`identify_noise`, :func:`edf_greenhall`) are the C code's test oracles.
:func:`allan_deviation_chunked` gives the same result bit for bit from chunks of samples read
in order (a log larger than memory), through the C core's out-of-core stream.
"""

from __future__ import annotations

import math
import os
import threading
from collections.abc import Callable, Iterable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Literal

import numpy as np
from scipy.special import gammaincinv

from imulab import _core
from imulab.errors import InputError

TauSpec = str | np.ndarray | list[float] | tuple[float, ...]  # octave|decade|dense|all or s

#: Confidence level of lo / hi: 68.3 % (two-sided, 15.85 % in each tail), as Stable32.
CONFIDENCE = 0.683
_P_LO = 0.5 + CONFIDENCE / 2.0  # 0.8415: chi2 quantile giving the lower variance bound
_P_HI = 0.5 - CONFIDENCE / 2.0  # 0.1585
#: Minimum number of (decimated) phase points for the lag-1 ACF noise identification.
NOISE_ID_MIN_POINTS = 30
#: At most this many decimated phase points enter the noise identification (the first ones):
#: rho's standard error is then <= 1 / sqrt(1e5) = 0.003, far inside its +-0.25 decision
#: bands, and a 1e7-sample log with a dense grid does not spend seconds on it.
NOISE_ID_MAX_POINTS = 100_000
#: Points per decade of the "dense" grid (before de-duplication after rounding m).
DENSE_PER_DECADE = 30
MIN_SAMPLES = 3
#: Sample rates accepted, Hz (one sample per 11.6 days .. 1 GHz).
FS_MIN = 1e-6
FS_MAX = 1e9
#: Largest |sample| accepted (IMU_ALLAN_MAX_ABS in csrc/include/imucore/allan.h).
MAX_ABS_SAMPLE = 1e100
#: Scratch buffers up to this many doubles (4 MiB) are kept per thread and reused: a fresh
#: buffer costs a page fault per 4 KiB page on first touch, as much as the 190,001-sample OADEV
#: itself; larger arrays get transparent huge pages from numpy and are allocated per call.
SCRATCH_MAX_DOUBLES = 1 << 19
#: Scratch of the noise identification: the decimated points of a group of taus (1 MiB).
NOISE_GROUP_DOUBLES = 1 << 17
#: Largest log for taus="all" (every m = 1 .. (n - 1) / 2: about n^2 / 4 second differences).
ALL_TAUS_MAX_SAMPLES = 1_000_000


@dataclass(frozen=True)
class AllanResult:
    """Overlapping Allan deviation of a rate signal, per tau (and per axis).

    Attributes
    ----------
    tau : (n_tau,) float64
        Averaging times in s (m / fs).
    m : (n_tau,) int64
        Cluster sizes in samples.
    adev : (n_tau,) or (n_tau, k) float64
        Overlapping Allan deviation in the unit of the samples (rad/s for a gyro, m/s^2 for an
        accelerometer); (n_tau,) for 1-d input, (n_tau, k) for (n, k) input.
    lo, hi : same shape as adev
        68.3 % chi-squared confidence bounds of adev (same unit).
    n_terms : (n_tau,) int64
        Number of terms of the overlapping estimator, n - 2m + 1.
    edf : same shape as adev
        Equivalent degrees of freedom (Greenhall & Riley) for the identified noise type.
    alpha : same shape as adev, int64
        Power-law exponent of the rate spectrum S_y(f) ~ f^alpha identified at each tau
        (2 white PM / quantization, 1 flicker PM, 0 white FM = white rate noise, -1 flicker FM =
        bias instability, -2 random walk FM = rate random walk).
    fs : float
        Sample rate in Hz.
    n : int
        Number of rate samples.
    notes : tuple of str
        How the result was obtained where it is not the textbook path (noise type carried over
        at taus with fewer than 30 decimated points, ...).
    """

    tau: np.ndarray
    m: np.ndarray
    adev: np.ndarray
    lo: np.ndarray
    hi: np.ndarray
    n_terms: np.ndarray
    edf: np.ndarray
    alpha: np.ndarray
    fs: float
    n: int
    notes: tuple[str, ...] = field(default=())

    @property
    def avar(self) -> np.ndarray:
        """Allan variance adev**2, same shape as adev (squared unit of the samples)."""
        return np.asarray(self.adev**2)

    @property
    def n_axes(self) -> int:
        """Number of axes k (1 for 1-d input)."""
        return 1 if self.adev.ndim == 1 else int(self.adev.shape[1])


# --- input and tau grid -----------------------------------------------------------------------


def _check_fs(fs: object) -> float:
    try:
        fs_f = float(fs)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"fs: expected a sample rate in Hz, got {fs!r}") from None
    if not math.isfinite(fs_f) or fs_f <= 0.0:
        raise InputError(f"fs: the sample rate must be a positive finite number of Hz, got {fs_f}")
    if not FS_MIN <= fs_f <= FS_MAX:  # tau = m / fs and the noise fit's tau^2 must stay finite
        raise InputError(f"fs: {fs_f:g} Hz is outside the supported {FS_MIN:g} .. {FS_MAX:g} Hz")
    return fs_f


def _as_samples(samples: object) -> np.ndarray:
    """samples as a C-contiguous float64 (n,) or (n, k) array (shape and dtype checked only;
    NaN, inf and huge values are found by the C phase build, see :func:`_find_bad_sample`)."""
    arr = np.asarray(samples)
    if arr.dtype == object or not (
        np.issubdtype(arr.dtype, np.floating) or np.issubdtype(arr.dtype, np.integer)
    ):
        raise InputError(f"samples: expected a real numeric array, got dtype {arr.dtype}")
    if arr.ndim not in (1, 2):
        raise InputError(f"samples: expected shape (n,) or (n, k), got {arr.shape}")
    if arr.ndim == 2 and arr.shape[1] < 1:
        raise InputError(f"samples: expected at least one column, got shape {arr.shape}")
    n = arr.shape[0]
    if n < MIN_SAMPLES:
        raise InputError(
            f"samples: too few samples for an Allan deviation: {n} (need at least {MIN_SAMPLES})"
        )
    return np.ascontiguousarray(arr, dtype=np.float64)


def _find_bad_sample(y: np.ndarray, row0: int = 0) -> InputError | None:
    """The InputError naming the first NaN / inf or beyond-MAX_ABS_SAMPLE sample of y (row
    numbers offset by row0), or None when every sample is fine."""
    bad = ~np.isfinite(y)
    if bad.any():
        idx = np.argwhere(bad)[0]
        where = f"row {row0 + idx[0]}" + (f", column {idx[1]}" if y.ndim == 2 else "")
        return InputError(f"samples: NaN or infinite value at {where} ({int(bad.sum())} in all)")
    huge = np.abs(y) > MAX_ABS_SAMPLE
    if huge.any():
        idx = np.argwhere(huge)[0]
        where = f"row {row0 + idx[0]}" + (f", column {idx[1]}" if y.ndim == 2 else "")
        return InputError(
            f"samples: value {y[tuple(idx)]:.3g} at {where} is beyond {MAX_ABS_SAMPLE:g} "
            "(no sensor reads that; check the units or the file)"
        )
    return None


def _validate(samples: object, fs: object) -> tuple[np.ndarray, float]:
    """Checked float64 samples and sample rate (every sample scanned here, in numpy)."""
    fs_f = _check_fs(fs)
    y = _as_samples(samples)
    err = _find_bad_sample(y)
    if err is not None:
        raise err
    return y, fs_f


def max_cluster_size(n: int) -> int:
    """Largest cluster size m for n samples: (n - 1) // 2, so every AVAR has >= 2 terms."""
    return max((n - 1) // 2, 0)


def tau_grid(n: int, fs: float, taus: TauSpec = "octave") -> np.ndarray:
    """Cluster sizes m (int64, increasing, unique) of a tau grid for n samples at fs Hz.

    Parameters
    ----------
    n : int
        Number of rate samples.
    fs : float
        Sample rate in Hz.
    taus : "octave" | "decade" | "dense" | "all" | array of seconds
        octave: m = 1, 2, 4, ...; decade: m = 1, 2, 5 x 10^k; dense: about 30 log-spaced m per
        decade, rounded and de-duplicated; all: every m (logs up to ALL_TAUS_MAX_SAMPLES
        samples, as Stable32's all-tau plots); an array: the given averaging times in s, rounded to
        whole samples (each must give 1 <= m <= (n - 1) / 2). The named grids run up to
        (n - 1) / 2 (docs/algorithms.md); Stable32 stops its octave list at about n / 4, so its
        tables are a prefix of ours.

    Returns
    -------
    m : (n_tau,) int64
    """
    m_max = max_cluster_size(n)
    if m_max < 1:
        raise InputError(f"samples: too few samples for an Allan deviation: {n} (need at least 3)")
    if isinstance(taus, str):
        if taus == "octave":
            m = 2 ** np.arange(int(math.floor(math.log2(m_max))) + 1, dtype=np.int64)
        elif taus == "decade":
            k = int(math.floor(math.log10(m_max))) + 1
            m = (np.array([1, 2, 5], dtype=np.int64)[None, :] * 10 ** np.arange(k)[:, None]).ravel()
        elif taus == "dense":
            top = math.log10(m_max)
            exps = np.arange(0.0, top + 1e-12, 1.0 / DENSE_PER_DECADE)
            m = np.unique(np.round(10.0**exps).astype(np.int64))
        elif taus == "all":
            if n > ALL_TAUS_MAX_SAMPLES:
                raise InputError(
                    f"taus: 'all' (every m = 1 .. (n - 1) / 2) is limited to "
                    f"{ALL_TAUS_MAX_SAMPLES:,} samples (its cost grows as n^2 / 4 second "
                    f"differences); this log has {n:,}: use taus='dense' (about "
                    f"{DENSE_PER_DECADE} per decade) or an array of averaging times"
                )
            m = np.arange(1, m_max + 1, dtype=np.int64)
        else:
            raise InputError(
                "taus: expected 'octave', 'decade', 'dense', 'all' or an array of seconds, "
                f"got {taus!r}"
            )
        m = m[(m >= 1) & (m <= m_max)]
        return np.unique(m)
    t = np.asarray(taus, dtype=np.float64).ravel()
    if t.size == 0:
        raise InputError("taus: expected at least one averaging time, got none")
    if not np.all(np.isfinite(t)) or np.any(t <= 0):
        raise InputError("taus: averaging times must be positive finite seconds")
    m = np.round(t * fs).astype(np.int64)
    bad = (m < 1) | (m > m_max)
    if bad.any():
        i = int(np.argmax(bad))
        raise InputError(
            f"taus: {t[i]:g} s is {m[i]} samples at {fs:g} Hz, outside 1..{m_max} "
            f"(the longest tau this log supports is {m_max / fs:g} s)"
        )
    return np.unique(m)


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
    bit), called directly to skip the distribution framework's per-call overhead. They depend on
    the edf alone, so the helper thread of a two-core call computes them beside the sums.
    """
    half = edf / 2.0
    lo = edf / (2.0 * gammaincinv(half, _P_LO))
    return np.stack([lo, edf / (2.0 * gammaincinv(half, _P_HI))])


def chi2_bounds(
    avar: np.ndarray, edf: np.ndarray, factors: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """68.3 % bounds of the deviation: sqrt(AVAR edf / chi2.ppf(0.8415 | 0.1585, edf)), from the
    :func:`chi2_factors` of edf (computed here unless given)."""
    f = chi2_factors(edf) if factors is None else factors
    return np.sqrt(avar * f[0]), np.sqrt(avar * f[1])


# --- the same in C, for every tau at once (the facade's path) ---------------------------------


_scratch = threading.local()


def _scratch_array(name: str, size: int) -> np.ndarray:
    """A float64 (size,) scratch array of this thread, reused across calls while it is at most
    SCRATCH_MAX_DOUBLES long (the caller must not keep it)."""
    if size > SCRATCH_MAX_DOUBLES:
        return np.empty(size)
    buf = getattr(_scratch, name, None)
    if buf is None or buf.size < size:
        buf = np.zeros(max(size, 1 << 12))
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
    raw = np.empty(m.size)
    points = int(np.minimum(-(-phase.size // m), NOISE_ID_MAX_POINTS).sum())
    # groups of taus of about 1 MiB of points: written and read back while still in cache
    work = _scratch_array("noise", max(NOISE_ID_MAX_POINTS, min(points, NOISE_GROUP_DOUBLES)))
    _core.allan_noise_id(
        phase, m.astype(np.float64), raw, NOISE_ID_MAX_POINTS, NOISE_ID_MIN_POINTS, work=work
    )
    return _carry_over(raw)


def _carry_over(raw: np.ndarray) -> tuple[np.ndarray, list[str]]:
    """alpha (n_tau,) int64 from raw (float64, NaN = not identifiable): each NaN takes the
    nearest identified smaller tau's alpha (0 when none), as :func:`identify_noise`."""
    ok = ~np.isnan(raw)
    notes: list[str] = []
    if ok.all():
        return raw.astype(np.int64), notes
    if not ok.any():
        notes.append(
            f"noise type not identifiable (fewer than {NOISE_ID_MIN_POINTS} points): "
            "white rate noise (alpha 0) assumed for the confidence bounds"
        )
        return np.zeros(raw.size, dtype=np.int64), notes
    last = np.maximum.accumulate(np.where(ok, np.arange(raw.size), -1))
    filled = np.where(last >= 0, raw[np.maximum(last, 0)], 0.0)
    notes.append(
        f"noise type at the {int((~ok).sum())} longest taus (fewer than {NOISE_ID_MIN_POINTS} "
        "decimated points) carried over from the longest identified tau"
    )
    return filled.astype(np.int64), notes


def edf_c(alpha: np.ndarray, m: np.ndarray, n_phase: int) -> np.ndarray:
    """:func:`edf_greenhall` (overlapping) of every tau at once in C (csrc imu_allan_edf).

    alpha (n_tau,) int, m (n_tau,) int64, n_phase = n + 1 -> edf (n_tau,) float64.
    """
    out = np.empty(m.size)
    _core.allan_edf(alpha.astype(np.float64), m.astype(np.float64), int(n_phase), out)
    return out


# --- the public entry ------------------------------------------------------------------------


# --- two cores for one call: the sums of the short taus beside everything else ----------------

#: Work of one axis (in second differences, KERNEL_COST each) from which a call uses a second
#: core: about 1 ms of the kernel; below it the hand-off (~50 us) would not pay.
PARALLEL_MIN_WORK = 4e6
#: Cost of one decimated point of the noise identification and of one tau's edf, in second
#: differences of the kernel (measured on 190,001 and 1,000,001 samples, dense and octave grids:
#: 0.24 to 0.32 ns a difference, 9 to 12 differences a point, 17,000 to 30,000 an edf).
NOISE_POINT_COST = 10.0
EDF_TAU_COST = 20_000.0

_helper: ThreadPoolExecutor | None = None
_helper_free = threading.Lock()  # held while the helper thread runs a call's share


def _cores() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _split(n: int, m: np.ndarray) -> int:
    """s such that the sums of m[:s] (this thread) take about as long as the noise
    identification, the edf and the sums of m[s:] (the helper); 0 when one core is enough."""
    sums = (n - 2 * m + 1).astype(np.float64)
    points = np.minimum(-(-(n + 1) // m), NOISE_ID_MAX_POINTS).astype(np.float64)
    other = NOISE_POINT_COST * float(points.sum()) + EDF_TAU_COST * m.size
    if float(sums.sum()) + other < PARALLEL_MIN_WORK or _cores() < 2:
        return 0
    # this thread's share A(s) = cumsum(sums)[s - 1]; the helper's B(s) = other + the rest
    mine = np.cumsum(sums)
    theirs = other + (mine[-1] - mine)
    return min(int(np.searchsorted(mine - theirs, 0.0)) + 1, m.size)


def _axis_tail(
    phase: np.ndarray, m: np.ndarray, s: int, n: int, out_avar: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """The helper's share for one axis: AVAR of m[s:] into out_avar (n_tau - s,), then alpha,
    edf (n_tau,), the bounds' :func:`chi2_factors` (2, n_tau) and the notes of every tau, from
    the phase (n + 1,)."""
    if s < m.size:
        _core.allan_from_phase(phase, m[s:].astype(np.float64), out_avar)
    alpha, notes = identify_noise_c(phase, m)
    edf = edf_c(alpha, m, n + 1)
    return alpha, edf, chi2_factors(edf), notes


def _avar_alpha_edf(
    y: np.ndarray, m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """AVAR, alpha and edf (n_tau, k), the terms (n_tau,), the bounds' chi2 factors
    (2, n_tau, k) of rate samples y (n,) or (n, k), and the notes; an axis at a time (one
    (n + 1,) phase buffer, this thread's scratch).

    On two or more cores a long axis is shared with a helper thread: this one sums the short
    taus while the helper sums the long ones, identifies the noise and computes the edf (the
    same C code on disjoint taus: the same bits as one thread doing all). A NaN / inf or
    beyond-MAX_ABS_SAMPLE sample (found by the C phase build) raises the InputError of
    :func:`_find_bad_sample`.
    """
    n = int(y.shape[0])
    k = 1 if y.ndim == 1 else int(y.shape[1])
    s = _split(n, m)
    shared = s > 0 and _helper_free.acquire(blocking=False)
    s = s if shared else m.size  # alone, this thread sums every tau
    mf = m.astype(np.float64)
    avar, edf = np.empty((m.size, k)), np.empty((m.size, k))
    alpha = np.empty((m.size, k), dtype=np.int64)
    factors = np.empty((2, m.size, k))
    notes: list[str] = []
    try:
        phase = _scratch_array("phase", n + 1).reshape(1, n + 1)
        for c in range(k):
            _axis_phase(y, c, phase)
            tail = np.empty(m.size - s)
            future = _helper_pool().submit(_axis_tail, phase[0], m, s, n, tail) if shared else None
            head = np.empty(s)
            _core.allan_from_phase(phase[0], mf[:s], head)
            share = _axis_tail(phase[0], m, s, n, tail) if future is None else future.result()
            alpha[:, c], edf[:, c], factors[:, :, c], axis_notes = share
            avar[:s, c], avar[s:, c] = head, tail
            _axis_notes(notes, axis_notes, c, k)
    finally:
        if shared:
            _helper_free.release()
    return avar, (n - 2 * m + 1).astype(np.int64), alpha, edf, factors, notes


def _axis_phase(y: np.ndarray, c: int, out: np.ndarray) -> None:
    """The phase of column c of y into out (1, n + 1); InputError on a bad sample."""
    try:
        _core.allan_phase(y, out, column=c)
    except ValueError as exc:
        raise _find_bad_sample(y) or InputError(f"samples: {exc}") from None


def _helper_pool() -> ThreadPoolExecutor:
    global _helper
    if _helper is None:
        _helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="imulab-allan")
    return _helper


def _result(
    m: np.ndarray,
    fs: float,
    n: int,
    avar: np.ndarray,
    terms: np.ndarray,
    alpha: np.ndarray,
    notes: list[str],
    squeeze: bool,
    edf: np.ndarray | None = None,
    factors: np.ndarray | None = None,
) -> AllanResult:
    """AllanResult from AVAR and alpha (n_tau, k): edf in C unless given, chi-squared bounds
    (from their factors (2, n_tau, k) when given)."""
    if edf is None:
        edf = np.empty(avar.shape)
        for c in range(avar.shape[1]):
            edf[:, c] = edf_c(alpha[:, c], m, n + 1)
    lo, hi = chi2_bounds(avar, edf, factors)

    def shape(a: np.ndarray) -> np.ndarray:
        return a[:, 0] if squeeze else a

    return AllanResult(
        tau=m / fs,
        m=m,
        adev=shape(np.sqrt(avar)),
        lo=shape(lo),
        hi=shape(hi),
        n_terms=terms,
        edf=shape(edf),
        alpha=shape(alpha),
        fs=fs,
        n=n,
        notes=tuple(notes),
    )


def _axis_notes(notes: list[str], axis_notes: list[str], c: int, k: int) -> None:
    """Append the notes of axis c (prefixed when there are several axes), without repeats."""
    for note in axis_notes:
        text = note if k == 1 else f"axis {c}: {note}"
        if text not in notes:
            notes.append(text)


def allan_deviation(
    samples: object,
    fs: float,
    taus: TauSpec = "octave",
    *,
    data_type: Literal["rate", "phase"] = "rate",
) -> AllanResult:
    """Overlapping Allan deviation with 68.3 % confidence bounds.

    AVAR(tau) = sum_k (x_{k+2m} - 2 x_{k+m} + x_k)^2 / (2 tau^2 (N - 2m + 1)), x the integrated
    rate (NIST SP 1065 eq. 14; IEEE Std 952 annex C). The bounds use the chi-squared interval
    with Greenhall & Riley's edf for the noise type found by Riley's lag-1 ACF method. The
    variance, the noise identification and the edf run in C; the slow numpy twins
    (:func:`identify_noise`, :func:`edf_greenhall`) are their test oracles.

    Parameters
    ----------
    samples : (n,) or (n, k) array
        Rate samples ("frequency" data: rad/s, m/s^2, fractional frequency), one column per
        axis, uniformly sampled at fs. With data_type="phase": phase samples (rad, m/s, s),
        converted to rate as diff(x) * fs (n - 1 rate samples).
    fs : float
        Sample rate in Hz (> 0).
    taus : "octave" | "decade" | "dense" | "all" | array of seconds
        The tau grid (see :func:`tau_grid`); m <= (n - 1) / 2 always.
    data_type : "rate" | "phase"
        What the samples are.

    Returns
    -------
    AllanResult

    Raises
    ------
    InputError
        Too few samples, NaN or inf, fs <= 0, a wrong shape, or taus out of range.
    """
    fs_f = _check_fs(fs)
    y = _as_samples(samples)
    if data_type == "phase":
        if y.shape[0] < MIN_SAMPLES + 1:
            raise InputError(
                f"samples: too few phase points for an Allan deviation: {y.shape[0]} "
                f"(need at least {MIN_SAMPLES + 1})"
            )
        err = _find_bad_sample(y)
        if err is not None:
            raise err
        y = np.ascontiguousarray(np.diff(y, axis=0) * fs_f)
    elif data_type != "rate":
        raise InputError(f"data_type: expected 'rate' or 'phase', got {data_type!r}")
    n = int(y.shape[0])
    m = tau_grid(n, fs_f, taus)
    avar, terms, alpha, edf, factors, notes = _avar_alpha_edf(y, m)
    return _result(
        m, fs_f, n, avar, terms, alpha, notes, squeeze=y.ndim == 1, edf=edf, factors=factors
    )


# --- out of core ---------------------------------------------------------------------------

#: A callable returning a fresh iterator over the samples of one channel, in order, as 1-d
#: float64 chunks of any lengths (it is called twice: the C stream makes two passes).
ChunkSource = Callable[[], Iterable[np.ndarray]]
#: progress(done, total): samples processed so far over both passes (total = 2 n).
Progress = Callable[[int, int], None]


class _Decimator:
    """The noise identification's points X[0], X[m], ... (at most NOISE_ID_MAX_POINTS per tau)
    gathered from the phase chunks of a stream, so the streamed alpha equals the in-memory one.
    """

    def __init__(self, n: int, m: np.ndarray) -> None:
        self.m = m
        count = np.minimum(-(-(n + 1) // m), NOISE_ID_MAX_POINTS)
        self.points = [np.zeros(int(c)) for c in count]  # X[0] = 0
        self.last = (count - 1) * m  # largest phase index wanted per tau

    def take(self, x: np.ndarray, first: int) -> None:
        """Gather from x = X[first .. first + len(x))."""
        end = first + x.size - 1
        for j, mj in enumerate(self.m):
            lo = -(-first // int(mj)) * int(mj)
            hi = min(end, int(self.last[j]))
            if lo <= hi:
                idx = np.arange(lo, hi + 1, int(mj))
                self.points[j][idx // mj] = x[idx - first]

    def alpha(self) -> tuple[np.ndarray, list[str]]:
        """alpha (n_tau,) and notes, as :func:`identify_noise_c` on the whole phase."""
        raw = np.empty(self.m.size)
        one = np.ones(1)
        for j, pts in enumerate(self.points):
            _core.allan_noise_id(pts, one, raw[j : j + 1], NOISE_ID_MAX_POINTS, NOISE_ID_MIN_POINTS)
        return _carry_over(raw)


def stream_ring_bytes(n: int, m_max: int) -> int:
    """Bytes of the ring buffer an out-of-core AVAR over n samples up to m_max holds."""
    return 8 * int(_core.allan_stream_ring_len(int(n), int(m_max)))


def _stream_channel(
    chunks: ChunkSource, n: int, m: np.ndarray, report: Callable[[int], None]
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """AVAR (n_tau,), terms, alpha and notes of one channel over two passes of chunks;
    report(done) after every chunk, done = samples of both passes so far (0 .. 2 n)."""
    mf = m.astype(np.float64)
    state = np.zeros(int(_core.ALLAN_STREAM_WORDS))
    ring_len = int(_core.allan_stream_ring_len(n, int(m.max())))
    try:
        ring = np.empty(ring_len)
    except MemoryError:
        raise InputError(
            f"taus: the longest tau ({int(m.max()):,} samples) needs a {8 * ring_len / 1e9:.1f} GB "
            "window of the phase in memory, more than is available: ask for shorter taus"
        ) from None
    sums = np.empty((2, m.size))
    _core.allan_stream_init(state, n, mf, ring, sums)
    seen = 0
    for chunk in chunks():
        y = np.ascontiguousarray(chunk, dtype=np.float64)
        if y.ndim != 1 or seen + y.size > n:
            raise InputError(f"samples: the chunks hold more than the {n:,} samples announced")
        try:
            _core.allan_stream_mean(state, y)
        except ValueError:
            raise _find_bad_sample(y, seen) or InputError("samples: bad chunk") from None
        seen += y.size
        report(seen)
    if seen != n:
        raise InputError(f"samples: the chunks hold {seen:,} samples, {n:,} announced")
    try:
        _core.allan_stream_begin_phase(state, ring)
    except ValueError as exc:
        raise InputError(f"samples: {exc}") from None
    dec = _Decimator(n, m)
    seen = 0
    for chunk in chunks():
        y = np.ascontiguousarray(chunk, dtype=np.float64)
        if seen + y.size > n:
            raise InputError("samples: the second pass gave more samples than the first")
        x = np.empty(y.size)
        _core.allan_stream_feed(state, mf, ring, sums, y, out_x=x)
        dec.take(x, seen + 1)
        seen += y.size
        report(n + seen)
    if seen != n:
        raise InputError("samples: the second pass gave fewer samples than the first")
    avar = np.empty(m.size)
    terms = np.empty(m.size)
    _core.allan_stream_finish(state, mf, sums, avar, terms)
    alpha, notes = dec.alpha()
    return avar, terms.astype(np.int64), alpha, notes


def allan_deviation_chunked(
    channels: list[ChunkSource],
    n: int,
    fs: float,
    taus: TauSpec = "octave",
    *,
    progress: Progress | None = None,
) -> AllanResult:
    """:func:`allan_deviation` of rate samples read in chunks, in bounded memory.

    Every channel is streamed twice through the C core (the mean, then the phase and the
    second-difference sums block by block); the memory held is one chunk, the ring buffer of
    2 m_max + 4096 phase points (:func:`stream_ring_bytes`) and the noise identification's
    decimated points. The result equals :func:`allan_deviation` on the whole (n, k) array bit
    for bit (AVAR, alpha, edf, bounds).

    Parameters
    ----------
    channels : list of k ChunkSource
        One callable per axis, each returning a fresh iterator of 1-d chunks [unit of y].
    n : int
        Number of samples of every channel.
    fs : float
        Sample rate in Hz.
    taus : as :func:`allan_deviation`
    progress : callable(done, total) or None
        Called after every chunk; total = 2 n k (two passes per channel).

    Returns
    -------
    AllanResult, adev (n_tau,) for one channel, (n_tau, k) for several.
    """
    fs_f = _check_fs(fs)
    if not channels:
        raise InputError("samples: expected at least one channel")
    if n < MIN_SAMPLES:
        raise InputError(
            f"samples: too few samples for an Allan deviation: {n} (need at least {MIN_SAMPLES})"
        )
    m = tau_grid(int(n), fs_f, taus)
    k = len(channels)
    avar = np.empty((m.size, k))
    alpha = np.empty((m.size, k), dtype=np.int64)
    terms = np.zeros(m.size, dtype=np.int64)
    notes: list[str] = []
    for c, source in enumerate(channels):

        def report(done: int, c: int = c) -> None:
            if progress is not None:
                progress(2 * n * c + done, 2 * n * k)

        avar[:, c], terms, alpha[:, c], axis_notes = _stream_channel(source, int(n), m, report)
        _axis_notes(notes, axis_notes, c, k)
    return _result(m, fs_f, int(n), avar, terms, alpha, notes, squeeze=k == 1)
