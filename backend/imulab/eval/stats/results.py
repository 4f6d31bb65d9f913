"""The result types of the rank tests and the two analyses (small frozen dataclasses)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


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
