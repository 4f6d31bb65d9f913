"""Rank tests for comparing attitude estimates (ALGORITHMS.md section 7).

Two analyses, and they answer different questions:

* :func:`thesis_analysis` reproduces the thesis: Friedman's rank-sum test on a blocks x treatments
  table of the *angles* (reference, EKF on filtered input, EKF on raw input), then Nemenyi's
  post-hoc test. It asks "do the three columns differ", not "which estimate is closer to the
  reference".
* :func:`error_block_analysis` is the sound one: it ranks the *absolute errors* of several
  estimators on blocks spaced beyond the error's autocorrelation time, so the blocks are close to
  independent, then runs Friedman, Nemenyi and Holm-corrected Wilcoxon signed-rank tests, and gives
  Demsar's critical difference.

References: M. Friedman, JASA 32 (1937) 675-701; P. B. Nemenyi, "Distribution-free multiple
comparisons", PhD thesis, Princeton (1963); J. Demsar, "Statistical Comparisons of Classifiers over
Multiple Data Sets", JMLR 7 (2006) 1-30; S. Holm, Scand. J. Statist. 6 (1979) 65-70.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np
from scipy import fft as sp_fft
from scipy import stats as sps

from imulab.errors import InputError
from imulab.eval.verdicts import ALPHA  # the default significance level


@dataclass(frozen=True)
class FriedmanResult:
    """Friedman rank-sum test (ties get mid-ranks; the statistic is tie-corrected, as R does).

    Attributes:
        statistic: chi-squared statistic.
        p_value: upper tail of chi-squared with ``df`` degrees of freedom.
        df: k - 1.
        n_blocks: number of blocks (rows).
        k: number of treatments (columns).
        average_ranks: (k,) mean rank of each treatment, 1 = smallest value.
        treatments: the treatment names.
    """

    statistic: float
    p_value: float
    df: int
    n_blocks: int
    k: int
    average_ranks: tuple[float, ...]
    treatments: tuple[str, ...]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "statistic": self.statistic,
            "p_value": self.p_value,
            "df": self.df,
            "n_blocks": self.n_blocks,
            "k": self.k,
            "treatments": list(self.treatments),
            "average_ranks": list(self.average_ranks),
        }


@dataclass(frozen=True)
class NemenyiResult:
    """Nemenyi's all-pairs test after Friedman (the q approximation of R's PMCMR).

    Attributes:
        treatments: the treatment names.
        p_values: (k, k) symmetric matrix of p-values, 1 on the diagonal.
        average_ranks: (k,) mean rank of each treatment.
        critical_difference: Demsar's CD = q_alpha sqrt(k (k + 1) / (6 n)) at ``alpha``.
        alpha: the level of the critical difference.
        n_blocks: number of blocks.
    """

    treatments: tuple[str, ...]
    p_values: np.ndarray
    average_ranks: tuple[float, ...]
    critical_difference: float
    alpha: float
    n_blocks: int

    def p(self, a: str, b: str) -> float:
        """The p-value of treatments ``a`` vs ``b``."""
        i, j = self.treatments.index(a), self.treatments.index(b)
        return float(self.p_values[i, j])

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready fields."""
        return {
            "treatments": list(self.treatments),
            "p_values": self.p_values.tolist(),
            "average_ranks": list(self.average_ranks),
            "critical_difference": self.critical_difference,
            "alpha": self.alpha,
            "n_blocks": self.n_blocks,
        }


@dataclass(frozen=True)
class WilcoxonPair:
    """One signed-rank test of treatment ``a`` against ``b`` over blocks.

    Attributes:
        a, b: treatment names.
        statistic: scipy's W (the smaller signed-rank sum).
        p_value: two-sided raw p-value.
        p_holm: Holm-adjusted p-value over all pairs.
        median_difference: median of a - b over blocks.
    """

    a: str
    b: str
    statistic: float
    p_value: float
    p_holm: float
    median_difference: float


@dataclass(frozen=True)
class CriticalDifference:
    """Demsar's critical-difference diagram as data (plot with :func:`cd_figure`).

    Attributes:
        treatments: names, sorted by average rank (best = lowest first).
        average_ranks: their average ranks.
        critical_difference: CD at ``alpha``.
        alpha: level.
        groups: maximal runs of treatments whose ranks differ by less than CD (drawn as bars).
    """

    treatments: tuple[str, ...]
    average_ranks: tuple[float, ...]
    critical_difference: float
    alpha: float
    groups: tuple[tuple[str, ...], ...]


@dataclass(frozen=True)
class ThesisAnalysis:
    """The thesis's test on a table of angles (see the module docstring for what it asks)."""

    friedman: FriedmanResult
    nemenyi: NemenyiResult
    question: str = (
        "Friedman + Nemenyi on the angles themselves: do the columns differ? "
        "(not: which estimate is closer to the reference)"
    )


@dataclass(frozen=True)
class PairedBlockTest:
    """Signed-rank test of estimator ``a`` against ``b`` on blocks sized for this pair.

    The blocks are ``spacing`` times the 1/e autocorrelation time of the paired difference
    d = |e_a| - |e_b| (the series a paired test is about), so a pair of good estimators is not
    held to the memory of the worst one.

    Attributes:
        a, b: estimator names.
        mean_a, mean_b: mean absolute error over the samples valid for both.
        block_length: samples per block.
        n_blocks: blocks used (those with at least half their samples valid).
        autocorrelation_samples: the difference's 1/e time, or None when it did not decay within
            half the record (the blocks are then n // min_blocks long and not independent).
        statistic: scipy's Wilcoxon W on the block means of d.
        p_value: two-sided raw p-value.
        p_holm: Holm-adjusted over all pairs of the analysis.
        median_difference: median over blocks of the block mean of d (a - b).
        min_p: the smallest two-sided p the exact test can give with ``n_blocks`` (2^(1 - n)).
    """

    a: str
    b: str
    mean_a: float
    mean_b: float
    block_length: int
    n_blocks: int
    autocorrelation_samples: int | None
    statistic: float
    p_value: float
    p_holm: float
    median_difference: float
    min_p: float


@dataclass(frozen=True)
class BlockAnalysis:
    """Rank tests on per-block mean absolute errors.

    Attributes:
        treatments: estimator names.
        block_means: (n_blocks, k) mean absolute error per block and estimator.
        block_length: samples per block.
        autocorrelation_samples: lag (samples) where the error's autocorrelation first falls
            below 1/e (the largest over estimators), or None when not estimated.
        n_dropped: blocks left out for having fewer than half their samples valid.
        block_lag1: largest lag-1 autocorrelation, over estimator pairs, of the block-mean
            differences (near 0 when the blocks are independent; NaN with fewer than 3 blocks).
        friedman, nemenyi: the tests on ``block_means``.
        wilcoxon: Holm-corrected signed-rank test of every pair on the common blocks.
        paired: Holm-corrected signed-rank test of every pair on blocks sized for that pair
            (:class:`PairedBlockTest`); :func:`verdict` uses these.
        mean_error: (k,) mean over blocks of the block means.
        cd: critical-difference diagram data.
        notes: caveats (too few blocks, a correlation time that does not decay).
        rate: sample rate in Hz when given (for messages).
    """

    treatments: tuple[str, ...]
    block_means: np.ndarray
    block_length: int
    autocorrelation_samples: int | None
    n_dropped: int
    block_lag1: float
    friedman: FriedmanResult
    nemenyi: NemenyiResult
    wilcoxon: tuple[WilcoxonPair, ...]
    paired: tuple[PairedBlockTest, ...]
    mean_error: tuple[float, ...]
    cd: CriticalDifference
    notes: tuple[str, ...] = field(default_factory=tuple)
    rate: float | None = None

    def pair(self, a: str, b: str) -> WilcoxonPair:
        """The common-block Wilcoxon result for ``a`` vs ``b`` (in either order)."""
        for w in self.wilcoxon:
            if {w.a, w.b} == {a, b}:
                return w
        raise KeyError(f"no pair {a!r}, {b!r}")

    def paired_test(self, a: str, b: str) -> PairedBlockTest:
        """The per-pair block test of ``a`` vs ``b`` (in either order)."""
        for w in self.paired:
            if {w.a, w.b} == {a, b}:
                return w
        raise KeyError(f"no pair {a!r}, {b!r}")


# -- input ------------------------------------------------------------------------------------


def _as_table(table: Any, names: Sequence[str] | None = None) -> tuple[np.ndarray, tuple[str, ...]]:
    """(n_blocks, k) float array and treatment names from an array, a DataFrame or a dict."""
    if isinstance(table, Mapping):
        names = tuple(str(k) for k in table)
        values = np.column_stack([np.asarray(v, dtype=np.float64) for v in table.values()])
    elif hasattr(table, "columns") and hasattr(table, "to_numpy"):
        names = tuple(str(c) for c in table.columns)
        values = np.asarray(table.to_numpy(), dtype=np.float64)
    else:
        values = np.asarray(table, dtype=np.float64)
    if values.ndim != 2:
        raise InputError(f"table must be 2-D (blocks x treatments), got shape {values.shape}")
    n, k = values.shape
    if k < 2:
        raise InputError(f"table has {k} treatment column; at least 2 are needed")
    if n < 2:
        raise InputError(f"table has {n} block; at least 2 are needed")
    bad = ~np.isfinite(values)
    if bad.any():
        row, col = (int(x[0]) for x in np.nonzero(bad))
        raise InputError(f"table has a non-finite value in block {row + 1}, column {col + 1}")
    if names is None:
        names = tuple(f"T{i + 1}" for i in range(k))
    names = tuple(names)
    if len(names) != k:
        raise InputError(f"{len(names)} treatment names for {k} columns")
    return values, names


def _ranks(values: np.ndarray) -> np.ndarray:
    return np.asarray(sps.rankdata(values, axis=1), dtype=np.float64)


# -- tests ------------------------------------------------------------------------------------


def friedman(table: Any, names: Sequence[str] | None = None) -> FriedmanResult:
    """Friedman's rank-sum test on a (n_blocks, k) table.

    chi2 = [12 / (n k (k + 1)) sum_j R_j^2 - 3 n (k + 1)] / C with R_j the rank sum of treatment
    j and C = 1 - sum(t^3 - t) / (n (k^3 - k)) the tie correction; p from chi-squared with k - 1
    degrees of freedom. Same as R's friedman.test and scipy.stats.friedmanchisquare (which needs
    k >= 3); a table whose every block is one tie gives 0 and p = 1.

    Parameters
    ----------
    table:
        (n_blocks, k) array-like, pandas DataFrame or {name: (n_blocks,) values}.
    names:
        Treatment names for a plain array.
    """
    values, names = _as_table(table, names)
    n, k = values.shape
    ranks = _ranks(values)
    statistic = _friedman_statistic(values, ranks)
    p = float(sps.chi2.sf(statistic, k - 1))
    return FriedmanResult(
        statistic=statistic,
        p_value=p,
        df=k - 1,
        n_blocks=n,
        k=k,
        average_ranks=tuple(float(r) for r in ranks.mean(axis=0)),
        treatments=names,
    )


def _friedman_statistic(values: np.ndarray, ranks: np.ndarray) -> float:
    n, k = values.shape
    rank_sums = ranks.sum(axis=0)
    chi2 = 12.0 / (n * k * (k + 1)) * float(np.sum(rank_sums**2)) - 3.0 * n * (k + 1)
    ties = 0.0
    for row in values:
        _, counts = np.unique(row, return_counts=True)
        ties += float(np.sum(counts.astype(np.float64) ** 3 - counts))
    correction = 1.0 - ties / (n * (k**3 - k))
    if correction <= 1e-12:
        return 0.0  # every block is one tie: no evidence of any difference
    return max(chi2 / correction, 0.0)


def critical_difference(k: int, n_blocks: int, alpha: float = ALPHA) -> float:
    """Demsar's (2006, eq. 5) Nemenyi critical difference of average ranks.

    CD = q_alpha sqrt(k (k + 1) / (6 n)), q_alpha = studentized range quantile(1 - alpha, k, inf)
    / sqrt(2) (q_0.05 = 2.343 for k = 3, Demsar's Table 5).
    """
    if not 0.0 < alpha < 1.0:
        raise InputError(f"alpha must be between 0 and 1, not {alpha}")
    q_alpha = float(sps.studentized_range.ppf(1.0 - alpha, k, np.inf)) / math.sqrt(2.0)
    return q_alpha * math.sqrt(k * (k + 1) / (6.0 * n_blocks))


def nemenyi(table: Any, names: Sequence[str] | None = None, alpha: float = ALPHA) -> NemenyiResult:
    """Nemenyi's post-hoc test of every pair after Friedman (Demsar 2006).

    For mean ranks R_i, R_j over n blocks of k treatments, q = |R_i - R_j| / sqrt(k (k + 1) /
    (6 n)) and p = P(Q_{k, inf} > q sqrt(2)), Q the studentized range: R PMCMR's
    posthoc.friedman.nemenyi.test and scikit-posthocs' posthoc_nemenyi_friedman.
    """
    values, names = _as_table(table, names)
    n, k = values.shape
    mean_ranks = _ranks(values).mean(axis=0)
    scale = math.sqrt(k * (k + 1) / (6.0 * n))
    diff = np.abs(mean_ranks[:, None] - mean_ranks[None, :]) / scale
    p_values = np.asarray(sps.studentized_range.sf(diff * math.sqrt(2.0), k, np.inf))
    p_values = np.clip(p_values, 0.0, 1.0)
    np.fill_diagonal(p_values, 1.0)
    return NemenyiResult(
        treatments=names,
        p_values=p_values,
        average_ranks=tuple(float(r) for r in mean_ranks),
        critical_difference=critical_difference(k, n, alpha),
        alpha=alpha,
        n_blocks=n,
    )


def holm(p_values: Sequence[float]) -> np.ndarray:
    """Holm's step-down adjustment: p_(i) * (m - i + 1), made monotone, capped at 1."""
    p = np.asarray(p_values, dtype=np.float64)
    m = p.size
    order = np.argsort(p, kind="stable")
    adjusted = np.maximum.accumulate(p[order] * (m - np.arange(m)))
    out = np.empty(m)
    out[order] = np.minimum(adjusted, 1.0)
    return out


def wilcoxon_pairs(table: Any, names: Sequence[str] | None = None) -> tuple[WilcoxonPair, ...]:
    """Two-sided Wilcoxon signed-rank test of every pair of treatments, Holm-corrected.

    Zero differences are dropped (Wilcoxon's method, scipy's ``zero_method="wilcox"``); a pair
    whose differences are all zero gets p = 1.
    """
    values, names = _as_table(table, names)
    k = values.shape[1]
    pairs = [(i, j) for i in range(k) for j in range(i + 1, k)]
    raw: list[tuple[float, float]] = []
    for i, j in pairs:
        d = values[:, i] - values[:, j]
        if np.all(d == 0):
            raw.append((0.0, 1.0))
            continue
        res = sps.wilcoxon(values[:, i], values[:, j])
        raw.append((float(res.statistic), float(res.pvalue)))
    adjusted = holm([p for _, p in raw])
    return tuple(
        WilcoxonPair(
            a=names[i],
            b=names[j],
            statistic=stat,
            p_value=p,
            p_holm=float(adjusted[m]),
            median_difference=float(np.median(values[:, i] - values[:, j])),
        )
        for m, ((i, j), (stat, p)) in enumerate(zip(pairs, raw, strict=True))
    )


def cd_diagram(
    average_ranks: Sequence[float],
    treatments: Sequence[str],
    n_blocks: int,
    alpha: float = ALPHA,
) -> CriticalDifference:
    """Demsar's critical-difference diagram as data: sorted ranks, CD, non-different groups."""
    k = len(treatments)
    cd = critical_difference(k, n_blocks, alpha)
    order = np.argsort(np.asarray(average_ranks, dtype=np.float64), kind="stable")
    names = tuple(treatments[i] for i in order)
    ranks = tuple(float(average_ranks[i]) for i in order)
    groups: list[tuple[str, ...]] = []
    for start in range(k):
        stop = start
        while stop + 1 < k and ranks[stop + 1] - ranks[start] < cd:
            stop += 1
        if stop > start and not any(set(names[start : stop + 1]) <= set(g) for g in groups):
            groups.append(names[start : stop + 1])
    return CriticalDifference(names, ranks, cd, alpha, tuple(groups))


def cd_figure(cd: CriticalDifference, title: str = "Average rank (lower is better)") -> dict:
    """A plotly figure (plain dict, no plotly import) of the critical-difference diagram."""
    y = list(range(len(cd.treatments), 0, -1))
    traces: list[dict[str, Any]] = [
        {
            "type": "scatter",
            "mode": "markers+text",
            "x": list(cd.average_ranks),
            "y": y,
            "text": list(cd.treatments),
            "textposition": "middle right",
            "name": "average rank",
            "showlegend": False,
        }
    ]
    for g, group in enumerate(cd.groups):
        xs = [cd.average_ranks[cd.treatments.index(name)] for name in group]
        level = -0.3 * (g + 1)
        traces.append(
            {
                "type": "scatter",
                "mode": "lines",
                "x": [min(xs), max(xs)],
                "y": [level, level],
                "line": {"width": 4},
                "name": "no significant difference",
                "showlegend": g == 0,
            }
        )
    lo = min(cd.average_ranks)
    traces.append(
        {
            "type": "scatter",
            "mode": "lines",
            "x": [lo, lo + cd.critical_difference],
            "y": [len(cd.treatments) + 0.7] * 2,
            "line": {"width": 2, "color": "black"},
            "name": f"CD = {cd.critical_difference:.3f} (alpha {cd.alpha:g})",
        }
    )
    return {
        "data": traces,
        "layout": {
            "title": {"text": title},
            "xaxis": {"title": {"text": "average rank"}},
            "yaxis": {"visible": False},
        },
    }


# -- the two analyses -------------------------------------------------------------------------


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
    if len(errors) < 2:
        raise InputError(f"{len(errors)} estimator given; at least 2 are needed to compare")
    names = tuple(str(k) for k in errors)
    series = [np.abs(np.asarray(v, dtype=np.float64)).ravel() for v in errors.values()]
    n = series[0].size
    for name, s in zip(names, series, strict=True):
        if s.size != n:
            raise InputError(f"error series {name!r} has {s.size} samples, expected {n}")
    stacked = np.column_stack(series)
    notes: list[str] = []
    tau: int | None = None
    if block_length is None:
        if autocorr:
            taus = [autocorrelation_time(s) for s in series]
            if any(t is None for t in taus):
                notes.append(
                    "the error's autocorrelation does not fall below 1/e within half the record: "
                    "the blocks below are not independent and the p-values are optimistic"
                )
                block_length = max(1, n // min_blocks)
            else:
                tau = max(int(t) for t in taus if t is not None)
                block_length = max(1, int(math.ceil(spacing * tau)))
        else:
            block_length = 1
            notes.append(
                "every sample is a block: serially correlated, the p-values are optimistic"
            )
    if block_length < 1:
        raise InputError(f"block_length must be at least 1, not {block_length}")
    n_blocks = n // block_length
    if n_blocks < 2:
        raise InputError(
            f"{n} samples make {n_blocks} block of {block_length} samples; at least 2 are needed"
        )
    blocks = stacked[: n_blocks * block_length].reshape(n_blocks, block_length, len(names))
    ok = np.all(np.isfinite(blocks), axis=2)  # samples valid for every estimator
    counts = ok.sum(axis=1)
    keep = counts >= 0.5 * block_length
    sums = np.where(ok[:, :, None], blocks, 0.0).sum(axis=1)
    means = sums[keep] / counts[keep, None]
    n_dropped = int((~keep).sum())
    if means.shape[0] < 2:
        raise InputError(
            f"only {means.shape[0]} blocks of {block_length} samples have a valid error in at "
            "least half their samples; at least 2 are needed"
        )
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
    ne = nemenyi(means, names, alpha=alpha)
    paired = _paired_tests(names, stacked, autocorr, block_length, tau, spacing, min_blocks)
    return BlockAnalysis(
        treatments=names,
        block_means=means,
        block_length=int(block_length),
        autocorrelation_samples=tau,
        n_dropped=n_dropped,
        block_lag1=lag1,
        friedman=fr,
        nemenyi=ne,
        wilcoxon=wilcoxon_pairs(means, names),
        paired=paired,
        mean_error=tuple(float(m) for m in means.mean(axis=0)),
        cd=cd_diagram(fr.average_ranks, names, means.shape[0], alpha),
        notes=tuple(notes),
        rate=rate,
    )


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


def _samples(count: int, rate: float | None) -> str:
    if rate is None:
        return f"{count} samples"
    return f"{count} samples ({count / rate:.3g} s)"


def _fmt_p(p: float) -> str:
    if p <= 0.0:
        return "< 1e-300"
    return f"{p:.2g}" if p >= 1e-4 else f"{p:.1e}"


def verdict(
    analysis: BlockAnalysis | ThesisAnalysis,
    baseline: str | None = None,
    quantity: str = "error",
    unit: str = "deg",
    alpha: float = ALPHA,
) -> list[str]:
    """Plain-language sentences on what the tests show.

    For a :class:`BlockAnalysis`, each estimator is compared with ``baseline`` (default: the
    first) by its mean error and the per-pair block Wilcoxon test (:class:`PairedBlockTest`),
    Holm-corrected over these k - 1 comparisons, e.g. "filtered reduces roll error from 2.31 to
    1.12 deg (Wilcoxon signed-rank, Holm p = 3.1e-06, 40 blocks of 580 samples, ...)" or
    "smoothed does not help here: ...". The block count and the smallest p it allows are stated,
    so a long error memory reads as "too little data", not as "no effect". For a
    :class:`ThesisAnalysis` it says what the thesis's test can and cannot conclude.
    """
    if isinstance(analysis, ThesisAnalysis):
        return _thesis_verdict(analysis, alpha)
    names = analysis.treatments
    base = baseline if baseline is not None else names[0]
    if base not in names:
        raise InputError(f"baseline {base!r} is not one of {', '.join(names)}")
    out: list[str] = []
    fr = analysis.friedman
    n_common = analysis.block_means.shape[0]
    if fr.p_value > alpha:
        out.append(
            f"no estimator differs significantly in {quantity} (Friedman chi-squared = "
            f"{fr.statistic:.4g}, p = {_fmt_p(fr.p_value)}, {n_common} common blocks of "
            f"{_samples(analysis.block_length, analysis.rate)})"
        )
    others = [name for name in names if name != base]
    tests = [analysis.paired_test(name, base) for name in others]
    # The family is the comparisons reported here (each estimator against the baseline).
    family = holm([t.p_value for t in tests])
    for name, t, p_adj in zip(others, tests, family, strict=True):
        t = replace(t, p_holm=float(p_adj))
        x, y = (t.mean_b, t.mean_a) if t.a == name else (t.mean_a, t.mean_b)
        where = f"{t.n_blocks} blocks of {_samples(t.block_length, analysis.rate)}"
        if t.autocorrelation_samples is not None:
            tau = _samples(t.autocorrelation_samples, analysis.rate)
            where += f", the difference's 1/e autocorrelation time being {tau}"
        else:
            where += ", the difference does not decorrelate: blocks not independent"
        stats = f"Wilcoxon signed-rank, Holm p = {_fmt_p(t.p_holm)}, {where}"
        if t.min_p > alpha:
            stats += f"; with {t.n_blocks} blocks no p below {_fmt_p(t.min_p)} is possible"
        if t.p_holm <= alpha and y < x:
            out.append(f"{name} reduces {quantity} from {x:.3g} to {y:.3g} {unit} ({stats})")
        elif t.p_holm <= alpha:
            out.append(
                f"{name} does not help here: it raises {quantity} from {x:.3g} to {y:.3g} "
                f"{unit} ({stats})"
            )
        elif y < x:
            out.append(
                f"{name}: {quantity} {y:.3g} vs {x:.3g} {unit} for {base}, lower but not "
                f"significantly ({stats})"
            )
        else:
            out.append(
                f"{name} does not help here: {quantity} {y:.3g} vs {x:.3g} {unit} for {base}, "
                f"no significant difference ({stats})"
            )
    out.extend(analysis.notes)
    return out


def _thesis_verdict(analysis: ThesisAnalysis, alpha: float) -> list[str]:
    fr, ne = analysis.friedman, analysis.nemenyi
    out = [
        f"Friedman chi-squared = {fr.statistic:.4f}, df = {fr.df}, p = {_fmt_p(fr.p_value)} over "
        f"{fr.n_blocks} blocks: the columns "
        + ("differ" if fr.p_value <= alpha else "do not differ significantly")
        + f" at alpha = {alpha:g}."
    ]
    names = ne.treatments
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            p = float(ne.p_values[i, j])
            verb = "differ" if p <= alpha else "do not differ significantly"
            out.append(f"Nemenyi: {names[i]} and {names[j]} {verb} (p = {_fmt_p(p)}).")
    out.append(
        "This tests whether the angle columns differ, not which estimate is closer to the "
        "reference; compare absolute errors on independent blocks for that."
    )
    return out
