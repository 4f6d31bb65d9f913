"""The statistics in words: what the block tests and the thesis's test show, and do not."""

from __future__ import annotations

from dataclasses import replace

from imulab.errors import InputError
from imulab.eval.stats.rank_tests import holm
from imulab.eval.stats.results import BlockAnalysis, ThesisAnalysis
from imulab.eval.verdicts import ALPHA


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
