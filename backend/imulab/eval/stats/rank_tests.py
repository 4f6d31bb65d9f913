"""Friedman's test, Nemenyi's post-hoc test, Holm's adjustment and paired Wilcoxon tests.

Nemenyi's p-values come from scikit-posthocs (``posthoc_nemenyi_friedman``) and Friedman's
statistic from scipy (``friedmanchisquare``) where it applies; imulab keeps its own Friedman
statistic only for two treatments, which scipy refuses (it needs k >= 3), and for a table whose
every block is one tie (scipy divides by a zero tie correction: imulab answers 0, p = 1).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from imulab.errors import InputError
from imulab.eval.stats.results import FriedmanResult, NemenyiResult, WilcoxonPair
from imulab.eval.verdicts import ALPHA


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
    from scipy import stats as sps  # lazy: 20 MB the server need not hold at start-up

    return np.asarray(sps.rankdata(values, axis=1), dtype=np.float64)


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
    from scipy import stats as sps  # lazy: 20 MB the server need not hold at start-up

    if k >= 3 and not _every_block_tied(values):
        statistic = float(sps.friedmanchisquare(*values.T).statistic)
    else:  # scipy needs k >= 3 and divides by a zero tie correction when every block is tied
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


def _every_block_tied(values: np.ndarray) -> bool:
    """True when every block (row) holds one value only."""
    return bool(np.all(values == values[:, :1]))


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
    from scipy import stats as sps  # lazy: 20 MB the server need not hold at start-up

    q_alpha = float(sps.studentized_range.ppf(1.0 - alpha, k, np.inf)) / math.sqrt(2.0)
    return q_alpha * math.sqrt(k * (k + 1) / (6.0 * n_blocks))


def nemenyi(table: Any, names: Sequence[str] | None = None, alpha: float = ALPHA) -> NemenyiResult:
    """Nemenyi's post-hoc test of every pair after Friedman (Demsar 2006).

    For mean ranks R_i, R_j over n blocks of k treatments, q = |R_i - R_j| / sqrt(k (k + 1) /
    (6 n)) and p = P(Q_{k, inf} > q sqrt(2)), Q the studentized range: scikit-posthocs'
    posthoc_nemenyi_friedman, which gives R PMCMR's posthoc.friedman.nemenyi.test (the
    thesis's Figures 17 and 18, tests/eval/test_stats.py).
    """
    values, names = _as_table(table, names)
    n, k = values.shape
    mean_ranks = _ranks(values).mean(axis=0)
    # lazy: scikit-posthocs imports matplotlib, seaborn and statsmodels (about 2 s), which every
    # `imulab` command and the server's start would pay for; only a Nemenyi test needs it
    import scikit_posthocs as skp

    p_values = np.clip(skp.posthoc_nemenyi_friedman(values).to_numpy(dtype=np.float64), 0, 1)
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
    from scipy import stats as sps  # lazy: 20 MB the server need not hold at start-up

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
