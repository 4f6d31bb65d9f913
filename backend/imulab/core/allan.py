"""Overlapping Allan deviation of IMU rate signals with chi-squared confidence bounds.

The variance runs in C (csrc/src/allan.c, the phase / cumulative-sum form of IEEE Std 952 and
NIST SP 1065 eq. 14; docs/algorithms.md, "Allan deviation"), and so do the noise identification
and the edf of the 68.3 % bounds (:mod:`imulab.core.allan_ci`). This module validates the input,
builds the tau grid, runs each axis (on two cores: :mod:`imulab.core.allan_parallel`) and
assembles the result; :mod:`imulab.core.allan_stream` gives the same result bit for bit from
chunks of samples read in order (a log larger than memory).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from imulab import _core
from imulab.core import allan_parallel
from imulab.core.allan_ci import _scratch_array, chi2_bounds, edf_c
from imulab.errors import InputError

TauSpec = str | np.ndarray | list[float] | tuple[float, ...]  # octave|decade|dense|all or s

#: Points per decade of the "dense" grid (before de-duplication after rounding m).
DENSE_PER_DECADE = 30
MIN_SAMPLES = 3
#: Sample rates accepted, Hz (one sample per 11.6 days .. 1 GHz).
FS_MIN = 1e-6
FS_MAX = 1e9
#: Largest |sample| accepted (IMU_ALLAN_MAX_ABS in csrc/include/imucore/allan.h).
MAX_ABS_SAMPLE = 1e100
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
    if (
        type(samples) is np.ndarray
        and samples.dtype == np.float64
        and samples.ndim in (1, 2)
        and samples.flags.c_contiguous
        and samples.shape[0] >= MIN_SAMPLES
        and samples.size >= samples.shape[0]  # no (n, 0) array
    ):
        return samples  # the common case, without the checks' ~5 us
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


NAMED_GRIDS = ("octave", "decade", "dense", "all")


@functools.lru_cache(maxsize=64)
def _named_grid(m_max: int, taus: str) -> np.ndarray:
    """The cluster sizes (int64) of the octave, decade or dense grid up to m_max (see
    :func:`tau_grid`), computed once per (m_max, name): a repeated call (the dashboard's, a
    benchmark's) skips the ~50 us of the dense grid's rounding and de-duplication (at most a
    few hundred sizes a grid). Read-only; callers get a copy."""
    if taus == "octave":
        m = 2 ** np.arange(int(math.floor(math.log2(m_max))) + 1, dtype=np.int64)
    elif taus == "decade":
        k = int(math.floor(math.log10(m_max))) + 1
        m = (np.array([1, 2, 5], dtype=np.int64)[None, :] * 10 ** np.arange(k)[:, None]).ravel()
    else:  # "dense"
        top = math.log10(m_max)
        exps = np.arange(0.0, top + 1e-12, 1.0 / DENSE_PER_DECADE)
        m = np.unique(np.round(10.0**exps).astype(np.int64))
    m = np.unique(m[(m >= 1) & (m <= m_max)])
    m.setflags(write=False)
    return m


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
        if taus not in NAMED_GRIDS:
            raise InputError(
                "taus: expected 'octave', 'decade', 'dense', 'all' or an array of seconds, "
                f"got {taus!r}"
            )
        if taus == "all" and n > ALL_TAUS_MAX_SAMPLES:
            raise InputError(
                f"taus: 'all' (every m = 1 .. (n - 1) / 2) is limited to "
                f"{ALL_TAUS_MAX_SAMPLES:,} samples (its cost grows as n^2 / 4 second "
                f"differences); this log has {n:,}: use taus='dense' (about "
                f"{DENSE_PER_DECADE} per decade) or an array of averaging times"
            )
        if taus == "all":  # not cached: up to 4 MB a grid
            return np.arange(1, m_max + 1, dtype=np.int64)
        return _named_grid(m_max, taus).copy()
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


# --- the public entry ------------------------------------------------------------------------


def _avar_alpha_edf(
    y: np.ndarray, m: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """AVAR, alpha and edf (n_tau, k), the terms (n_tau,), the bounds' chi2 factors
    (2, n_tau, k) of rate samples y (n,) or (n, k), and the notes; an axis at a time (one
    (n + 1,) phase buffer, this thread's scratch).

    On two or more cores a long axis is shared with a helper thread
    (:func:`~imulab.core.allan_parallel.axis_shared`):
    the same C code on disjoint taus, so the same bits as one thread doing all. A NaN / inf or
    beyond-MAX_ABS_SAMPLE sample (found by the C phase build) raises the InputError of
    :func:`_find_bad_sample`.
    """
    n = int(y.shape[0])
    k = 1 if y.ndim == 1 else int(y.shape[1])
    avar, edf = np.empty((m.size, k)), np.empty((m.size, k))
    alpha = np.empty((m.size, k), dtype=np.int64)
    factors = np.empty((2, m.size, k))
    notes: list[str] = []
    phase = _scratch_array("phase", n + 1).reshape(1, n + 1)
    j = allan_parallel.noise_cut(n, m)
    helper = allan_parallel.helper_free  # the lock this call may hold (a fork replaces it)
    if j is not None and not helper.acquire(blocking=False):
        j = None  # the helper is busy with another caller's axis: alone
    try:
        for c in range(k):
            col = np.empty(m.size)
            if j is not None:
                column = allan_parallel.Column(y, c, phase, functools.partial(_axis_mean, y, c))
                share = allan_parallel.axis_shared(column, m, j, n, col)
            else:  # alone, this thread does every tau
                _axis_phase(y, c, phase)
                _core.allan_from_phase(phase[0], m.astype(np.float64), col)
                share = allan_parallel.noise_share(phase[0], m, n)
            alpha[:, c], edf[:, c], factors[:, :, c] = share[:3]
            avar[:, c] = col
            _axis_notes(notes, share[3], c, k)
    finally:
        if j is not None:
            helper.release()
    return avar, (n - 2 * m + 1).astype(np.int64), alpha, edf, factors, notes


def _axis_phase(y: np.ndarray, c: int, out: np.ndarray) -> None:
    """The phase of column c of y into out (1, n + 1); InputError on a bad sample."""
    try:
        _core.allan_phase(y, out, column=c)
    except ValueError as exc:
        raise _refused(y, exc) from None


def _axis_mean(y: np.ndarray, c: int) -> float:
    """The mean of column c of y, pass 1 of its phase; InputError on a bad sample."""
    try:
        return float(_core.allan_phase_mean(y, c))
    except ValueError as exc:
        raise _refused(y, exc) from None


def _refused(y: np.ndarray, exc: ValueError) -> InputError:
    """The InputError of the C phase build's refusal of y: the bad sample it names, if any."""
    return _find_bad_sample(y) or InputError(f"samples: {exc}")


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
    (:func:`~imulab.core.allan_ci.identify_noise`, :func:`~imulab.core.allan_ci.edf_greenhall`)
    are their test oracles.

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
