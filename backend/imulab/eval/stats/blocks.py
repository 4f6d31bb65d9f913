"""The two analyses: the thesis's test on angles, and rank tests on blocks of absolute errors.

:func:`error_block_analysis` makes blocks longer than the error's memory (its autocorrelation
time), so block means are close to independent, then runs Friedman, Nemenyi and Holm-corrected
Wilcoxon signed-rank tests and gives Demsar's critical difference.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np
from scipy import fft as sp_fft

from imulab.errors import InputError
from imulab.eval.stats.cd import cd_diagram
from imulab.eval.stats.rank_tests import _as_table, friedman, holm, nemenyi, wilcoxon_pairs
from imulab.eval.stats.results import BlockAnalysis, PairedBlockTest, ThesisAnalysis
from imulab.eval.verdicts import ALPHA


def thesis_analysis(
    table: Any, names: Sequence[str] | None = None, alpha: float = ALPHA
) -> ThesisAnalysis:
    """The thesis's test: Friedman, then Nemenyi, on a blocks x (reference, filtered, raw) table.

    This asks whether the columns differ as distributions of angles; it does not say which
    estimate is closer to the reference (use :func:`error_block_analysis` for that).
    """
    values, names = _as_table(table, names)
    return ThesisAnalysis(
        friedman=friedman(values, names), nemenyi=nemenyi(values, names, alpha=alpha)
    )


def autocorrelation_time(x: np.ndarray, max_lag: int | None = None) -> int | None:
    """First lag (samples) where the autocorrelation of ``x`` falls below 1/e, or None.

    NaN samples are left out of each lag's sum (the estimate is normalized by the number of valid
    pairs at that lag). Returns None when it does not fall below 1/e before ``max_lag``
    (default n // 2). A constant series has no correlation time: returns 1.
    """
    x = np.asarray(x, dtype=np.float64)
    valid = np.isfinite(x)
    n = x.size
    if valid.sum() < 3:
        return None
    centered = np.where(valid, x - np.mean(x[valid]), 0.0)
    size = sp_fft.next_fast_len(2 * n - 1, real=True)
    fx = sp_fft.rfft(centered, size)
    num = sp_fft.irfft(fx * np.conj(fx), size)[:n]
    if valid.all():
        pairs = np.arange(n, 0, -1, dtype=np.float64)  # n - lag valid pairs
    else:
        fm = sp_fft.rfft(valid.astype(np.float64), size)
        pairs = sp_fft.irfft(fm * np.conj(fm), size)[:n]
    if num[0] <= 0:
        return 1
    with np.errstate(divide="ignore", invalid="ignore"):
        acf = (num / np.maximum(np.round(pairs), 1.0)) / (num[0] / max(round(pairs[0]), 1.0))
    limit = n // 2 if max_lag is None else min(max_lag, n - 1)
    below = np.flatnonzero(acf[1 : limit + 1] < 1.0 / math.e)
    return int(below[0]) + 1 if below.size else None


def error_block_analysis(
    errors: Mapping[str, np.ndarray],
    autocorr: bool = True,
    block_length: int | None = None,
    spacing: float = 5.0,
    alpha: float = ALPHA,
    min_blocks: int = 10,
    rate: float | None = None,
) -> BlockAnalysis:
    """Compare estimators by the mean absolute error of blocks longer than the error's memory.

    Parameters
    ----------
    errors:
        {estimator name: (n,) error series} on a common time base (degrees, say); absolute values
        are taken. NaN samples are left out of block means: set NaN where a sample must not count
        (no reference, outside BROAD's movement mask).
    autocorr:
        Estimate the error's autocorrelation time (first lag below 1/e, largest over estimators)
        and make blocks ``spacing`` times that long, so neighbouring block means are close to
        independent. With False, ``block_length`` (default 1, i.e. every sample a block: the
        unsound, serially correlated version) is used.
    block_length:
        Force the block length in samples (overrides the estimate).
    spacing:
        Block length as a multiple of the autocorrelation time. For an exponentially correlated
        error with time constant T, the means of adjacent blocks of length s T correlate by
        (1 - e^-s)^2 / (2 (s - 1 + e^-s)): 0.33 for s = 2, 0.12 for s = 5 (the default), 0.06 for
        s = 10. ``block_lag1`` reports what the data show.
    alpha:
        Level for the critical difference.
    min_blocks:
        Fewer blocks than this add a note that the tests have little power.
    rate:
        Sample rate in Hz, only to state block lengths in seconds.
    """
    names, series = _error_series(errors)
    stacked = np.column_stack(series)
    notes: list[str] = []
    tau: int | None = None
    if block_length is None:
        block_length, tau = _choose_block_length(series, autocorr, spacing, min_blocks, notes)
    means, n_dropped = _common_block_means(stacked, block_length)
    if means.shape[0] < min_blocks:
        notes.append(
            f"only {means.shape[0]} blocks of {block_length} samples: the tests have little power"
        )
    lag1 = _block_lag1(means)
    if lag1 > 0.3:
        notes.append(
            f"block means of the differences still correlate (lag-1 r = {lag1:.2f}): "
            "the p-values are optimistic; use longer blocks"
        )
    fr = friedman(means, names)
    return BlockAnalysis(
        treatments=names,
        block_means=means,
        block_length=int(block_length),
        autocorrelation_samples=tau,
        n_dropped=n_dropped,
        block_lag1=lag1,
        friedman=fr,
        nemenyi=nemenyi(means, names, alpha=alpha),
        wilcoxon=wilcoxon_pairs(means, names),
        paired=_paired_tests(names, stacked, autocorr, block_length, tau, spacing, min_blocks),
        mean_error=tuple(float(m) for m in means.mean(axis=0)),
        cd=cd_diagram(fr.average_ranks, names, means.shape[0], alpha),
        notes=tuple(notes),
        rate=rate,
    )


def _error_series(errors: Mapping[str, np.ndarray]) -> tuple[tuple[str, ...], list[np.ndarray]]:
    """Names and (n,) absolute error series, checked: at least 2, all of one length."""
    if len(errors) < 2:
        raise InputError(f"{len(errors)} estimator given; at least 2 are needed to compare")
    names = tuple(str(k) for k in errors)
    series = [np.abs(np.asarray(v, dtype=np.float64)).ravel() for v in errors.values()]
    n = series[0].size
    for name, s in zip(names, series, strict=True):
        if s.size != n:
            raise InputError(f"error series {name!r} has {s.size} samples, expected {n}")
    return names, series


def _choose_block_length(
    series: list[np.ndarray], autocorr: bool, spacing: float, min_blocks: int, notes: list[str]
) -> tuple[int, int | None]:
    """Block length (samples) and the autocorrelation time it follows (None when not used);
    appends to ``notes`` why the blocks may not be independent."""
    n = series[0].size
    if not autocorr:
        notes.append("every sample is a block: serially correlated, the p-values are optimistic")
        return 1, None
    taus = [autocorrelation_time(s) for s in series]
    if any(t is None for t in taus):
        notes.append(
            "the error's autocorrelation does not fall below 1/e within half the record: "
            "the blocks below are not independent and the p-values are optimistic"
        )
        return max(1, n // min_blocks), None
    tau = max(int(t) for t in taus if t is not None)
    return max(1, int(math.ceil(spacing * tau))), tau


def _common_block_means(stacked: np.ndarray, block_length: int) -> tuple[np.ndarray, int]:
    """(n_blocks, k) means over the samples valid for every estimator, of the blocks with at
    least half their samples valid, and how many blocks were dropped."""
    n, k = stacked.shape
    if block_length < 1:
        raise InputError(f"block_length must be at least 1, not {block_length}")
    n_blocks = n // block_length
    if n_blocks < 2:
        raise InputError(
            f"{n} samples make {n_blocks} block{'' if n_blocks == 1 else 's'} of {block_length} "
            "samples; at least 2 are needed"
        )
    blocks = stacked[: n_blocks * block_length].reshape(n_blocks, block_length, k)
    ok = np.all(np.isfinite(blocks), axis=2)  # samples valid for every estimator
    counts = ok.sum(axis=1)
    keep = counts >= 0.5 * block_length
    sums = np.where(ok[:, :, None], blocks, 0.0).sum(axis=1)
    means = sums[keep] / counts[keep, None]
    if means.shape[0] < 2:
        raise InputError(
            f"only {means.shape[0]} blocks of {block_length} samples have a valid error in at "
            "least half their samples; at least 2 are needed"
        )
    return means, int((~keep).sum())


def _block_means(x: np.ndarray, length: int) -> np.ndarray:
    """Means of the finite samples of each whole block of (n,) ``x`` with at least half valid."""
    n_blocks = x.size // length
    blocks = x[: n_blocks * length].reshape(n_blocks, length)
    ok = np.isfinite(blocks)
    counts = ok.sum(axis=1)
    keep = counts >= 0.5 * length
    sums = np.where(ok, blocks, 0.0).sum(axis=1)
    return np.asarray(sums[keep] / counts[keep], dtype=np.float64)


def paired_block_test(
    a: np.ndarray,
    b: np.ndarray,
    names: tuple[str, str] = ("a", "b"),
    spacing: float = 5.0,
    min_blocks: int = 10,
    block_length: int | None = None,
) -> PairedBlockTest:
    """Wilcoxon signed-rank test of |a| against |b| on blocks of ``spacing`` autocorrelation times.

    Parameters
    ----------
    a, b:
        (n,) error series on one time base; NaN where a sample must not count.
    names:
        Their names, for the result.
    spacing, min_blocks:
        As in :func:`error_block_analysis`; the autocorrelation time is that of |a| - |b|.
    block_length:
        Force the block length in samples.
    """
    from scipy import stats as sps  # lazy: 20 MB the server need not hold at start-up

    ea, eb = np.abs(np.asarray(a, dtype=np.float64)), np.abs(np.asarray(b, dtype=np.float64))
    if ea.shape != eb.shape or ea.ndim != 1:
        raise InputError(f"paired series must be (n,) of one length, got {ea.shape}, {eb.shape}")
    d = ea - eb  # NaN where either is missing
    valid = np.isfinite(d)
    if valid.sum() < 2:
        raise InputError(f"{names[0]} and {names[1]} have {int(valid.sum())} common valid samples")
    tau: int | None = None
    if block_length is None:
        tau = autocorrelation_time(d)
        n = d.size
        block_length = (
            max(1, n // min_blocks) if tau is None else max(1, int(math.ceil(spacing * tau)))
        )
    means = _block_means(d, block_length)
    n_blocks = int(means.size)
    if n_blocks == 0 or np.all(means == 0):
        stat, p = 0.0, 1.0
    else:
        res = sps.wilcoxon(means)
        stat, p = float(res.statistic), float(res.pvalue)
    return PairedBlockTest(
        a=names[0],
        b=names[1],
        mean_a=float(np.mean(ea[valid])),
        mean_b=float(np.mean(eb[valid])),
        block_length=int(block_length),
        n_blocks=n_blocks,
        autocorrelation_samples=tau,
        statistic=stat,
        p_value=p,
        p_holm=p,
        median_difference=float(np.median(means)) if n_blocks else float("nan"),
        min_p=float(min(1.0, 2.0 ** (1 - n_blocks))) if n_blocks else 1.0,
    )


def _paired_tests(
    names: tuple[str, ...],
    stacked: np.ndarray,
    autocorr: bool,
    block_length: int,
    common_tau: int | None,
    spacing: float,
    min_blocks: int,
) -> tuple[PairedBlockTest, ...]:
    # With autocorr, every pair gets its own block length; otherwise the common one.
    fixed = None if autocorr and common_tau is not None else block_length
    tests = [
        paired_block_test(
            stacked[:, i], stacked[:, j], (names[i], names[j]), spacing, min_blocks, fixed
        )
        for i in range(len(names))
        for j in range(i + 1, len(names))
    ]
    adjusted = holm([t.p_value for t in tests])
    return tuple(replace(t, p_holm=float(p)) for t, p in zip(tests, adjusted, strict=True))


def _block_lag1(means: np.ndarray) -> float:
    if means.shape[0] < 3:
        return float("nan")
    k = means.shape[1]
    worst = 0.0
    for i in range(k):
        for j in range(i + 1, k):
            d = means[:, i] - means[:, j]
            d = d - d.mean()
            denom = float(np.dot(d, d))
            if denom > 0:
                worst = max(worst, abs(float(np.dot(d[:-1], d[1:])) / denom))
    return worst
