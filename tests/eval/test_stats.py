"""Rank tests against the thesis's published R output and scipy / scikit-posthocs."""

from __future__ import annotations

import argparse
import json
import math
import re

import numpy as np
import pytest
import scikit_posthocs as skp
from numpy.testing import assert_allclose
from scipy import stats as sps
from scipy.signal import lfilter
from thesis_tables import COLUMNS, PITCH, ROLL, YAW

from imulab.cli import stats as stats_cli
from imulab.errors import InputError
from imulab.eval import stats

REF, FILT, RAW = COLUMNS


def test_roll_friedman_matches_thesis_figure_14() -> None:
    # Thesis Figure 14 (R friedman.test): chi-squared = 39.7436, df = 2, p-value = 2.343e-09.
    res = stats.friedman(np.array(ROLL), COLUMNS)
    assert res.df == 2 and res.n_blocks == 40 and res.k == 3
    assert round(res.statistic, 4) == 39.7436
    assert_allclose(res.p_value, 2.343e-09, rtol=5e-4)


def test_roll_nemenyi_matches_thesis_figure_17() -> None:
    # Thesis Figure 17 (PMCMR posthoc.friedman.nemenyi.test), printed to 2-4 digits.
    ne = stats.nemenyi(np.array(ROLL), COLUMNS)
    assert_allclose(ne.p(FILT, REF), 0.00027, rtol=0.02)
    assert_allclose(ne.p(RAW, REF), 0.06526, rtol=1e-4)
    assert_allclose(ne.p(RAW, FILT), 2.3e-09, rtol=0.03)
    assert_allclose(ne.p_values, ne.p_values.T, rtol=0, atol=0)
    assert np.all(np.diag(ne.p_values) == 1.0)


def test_pitch_matches_thesis_figures_15_and_18() -> None:
    res = stats.friedman(np.array(PITCH), COLUMNS)
    assert round(res.statistic, 4) == 46.3077
    assert_allclose(res.p_value, 8.799e-11, rtol=5e-4)
    ne = stats.nemenyi(np.array(PITCH), COLUMNS)
    assert_allclose(ne.p(FILT, REF), 5.6e-10, rtol=0.02)
    assert_allclose(ne.p(RAW, REF), 0.37, rtol=0.02)
    assert_allclose(ne.p(RAW, FILT), 1.5e-06, rtol=0.03)


def test_yaw_table_as_printed_does_not_give_published_statistic() -> None:
    # Figure 16 publishes chi-squared = 59.1282 (p 1.447e-13) for Table 6, but the table as
    # printed gives 54.95. The defect is row 1: the three estimates start from the same state
    # (row 1 of Tables 4 and 5 is tied), but Table 6 prints them with 6, 7 and 9 decimals
    # (-3.471278, -3.4712782, -3.471278191), which breaks the tie. Tying row 1 reproduces
    # every published yaw number, Nemenyi included (Figure 19: 2.3e-09, 1.2e-11, 0.71).
    printed = np.array(YAW)
    res = stats.friedman(printed, COLUMNS)
    assert round(res.statistic, 4) != 59.1282
    assert_allclose(res.statistic, 54.95, rtol=1e-9)
    tied = printed.copy()
    tied[0, :] = tied[0, 0]
    fixed = stats.friedman(tied, COLUMNS)
    assert round(fixed.statistic, 4) == 59.1282
    assert_allclose(fixed.p_value, 1.447e-13, rtol=5e-4)
    ne = stats.nemenyi(tied, COLUMNS)
    assert_allclose(ne.p(FILT, REF), 2.3e-09, rtol=0.03)
    assert_allclose(ne.p(RAW, REF), 1.2e-11, rtol=0.05)
    assert_allclose(ne.p(RAW, FILT), 0.71, rtol=0.01)


@pytest.mark.parametrize("table", [ROLL, PITCH, YAW], ids=["roll", "pitch", "yaw"])
def test_matches_scipy_and_scikit_posthocs(table: tuple) -> None:
    values = np.array(table)
    res = stats.friedman(values)
    ref = sps.friedmanchisquare(*values.T)
    assert_allclose([res.statistic, res.p_value], [ref.statistic, ref.pvalue], rtol=1e-12)
    ne = stats.nemenyi(values)
    assert_allclose(ne.p_values, skp.posthoc_nemenyi_friedman(values).to_numpy(), rtol=1e-9)


def test_all_ties_is_no_evidence() -> None:
    res = stats.friedman(np.ones((10, 3)))
    assert res.statistic == 0.0 and res.p_value == 1.0
    assert_allclose(res.average_ranks, [2.0, 2.0, 2.0], rtol=0)


def test_friedman_formula_with_ties_and_two_treatments() -> None:
    # Tie-corrected closed form (Conover, Practical Nonparametric Statistics, 5.8) against scipy
    # for k = 3, and for k = 2 (which scipy refuses) against the sign-test identity: with no
    # ties, Friedman's chi-squared for k = 2 equals (n+ - n-)^2 / n.
    rng = np.random.default_rng(4)
    values = rng.integers(0, 4, size=(30, 3)).astype(float)
    ranks = sps.rankdata(values, axis=1)
    assert_allclose(
        stats._friedman_statistic(values, ranks),
        sps.friedmanchisquare(*values.T).statistic,
        rtol=1e-12,
    )
    pair = rng.standard_normal((25, 2))
    res = stats.friedman(pair)
    plus = int(np.sum(pair[:, 0] > pair[:, 1]))
    assert_allclose(res.statistic, (plus - (25 - plus)) ** 2 / 25, rtol=1e-12)
    assert res.df == 1


def test_average_ranks_and_critical_difference() -> None:
    res = stats.friedman(np.array(ROLL), COLUMNS)
    ranks = sps.rankdata(np.array(ROLL), axis=1).mean(axis=0)
    assert_allclose(res.average_ranks, ranks, rtol=1e-12)
    assert_allclose(sum(res.average_ranks), 6.0, rtol=1e-12)  # k (k + 1) / 2
    # Demsar 2006 Table 5(a), printed to 3 decimals: q_0.05 = 2.343 (k = 3), 3.164 (k = 10).
    assert_allclose(stats.critical_difference(3, 1) / math.sqrt(2.0), 2.343, atol=1e-3)
    assert_allclose(stats.critical_difference(10, 1) / math.sqrt(110 / 6), 3.164, atol=1e-3)
    ne = stats.nemenyi(np.array(ROLL), COLUMNS)
    assert_allclose(ne.critical_difference / math.sqrt(12 / 240), 2.343, atol=1e-3)


def test_holm_adjustment() -> None:
    # Holm 1979: sorted p (0.01, 0.02, 0.04) -> (0.03, 0.04, 0.04); monotone, capped at 1.
    assert_allclose(stats.holm([0.04, 0.01, 0.02]), [0.04, 0.03, 0.04], rtol=1e-12)
    assert_allclose(stats.holm([0.5, 0.6]), [1.0, 1.0], rtol=0)


def test_wilcoxon_pairs_holm_corrected() -> None:
    values = np.array(ROLL)
    pairs = stats.wilcoxon_pairs(values, COLUMNS)
    assert [(p.a, p.b) for p in pairs] == [(REF, FILT), (REF, RAW), (FILT, RAW)]
    raw = [sps.wilcoxon(values[:, i], values[:, j]).pvalue for i, j in ((0, 1), (0, 2), (1, 2))]
    assert_allclose([p.p_value for p in pairs], raw, rtol=1e-12)
    assert_allclose([p.p_holm for p in pairs], stats.holm(raw), rtol=1e-12)


def test_cd_diagram_groups_and_figure() -> None:
    cd = stats.cd_diagram([1.0, 1.2, 3.0, 3.1], ["a", "b", "c", "d"], n_blocks=100)
    assert cd.treatments == ("a", "b", "c", "d")
    assert_allclose(cd.critical_difference, stats.critical_difference(4, 100), rtol=0)
    assert cd.groups == (("a", "b"), ("c", "d"))
    fig = stats.cd_figure(cd)
    json.dumps(fig)
    assert fig["data"][0]["x"] == [1.0, 1.2, 3.0, 3.1]


def _ar1(rng: np.random.Generator, n: int, phi: float) -> np.ndarray:
    return lfilter([1.0], [1.0, -phi], rng.standard_normal(n))


def test_autocorrelation_time_of_ar1() -> None:
    # AR(1) with coefficient phi has rho(l) = phi^l: for phi = 0.9 the first lag below 1/e is
    # ceil(-1 / ln(0.9)) = 10 (rho(9) = 0.387, rho(10) = 0.349; the estimate's standard error at
    # n = 200,000 is about 0.006, so the margin is over 3 sigma).
    rng = np.random.default_rng(7)
    phi = 0.9
    x = _ar1(rng, 200_000, phi)
    assert stats.autocorrelation_time(x) == math.ceil(-1.0 / math.log(phi)) == 10
    x[::7] = np.nan  # NaN-safe
    assert stats.autocorrelation_time(x) == 10
    # phi = 0.999 decorrelates after about 1,000 samples: not within a max_lag of 50.
    assert stats.autocorrelation_time(_ar1(rng, 20_000, 0.999), max_lag=50) is None


def test_error_block_analysis_finds_the_better_estimator() -> None:
    rng = np.random.default_rng(11)
    n = 40_000
    base = _ar1(rng, n, 0.9)
    errors = {
        "raw": 2.0 + 0.5 * base + 0.2 * rng.standard_normal(n),
        "filtered": 1.0 + 0.5 * base + 0.2 * rng.standard_normal(n),
        "same": 2.0 + 0.5 * base + 0.2 * rng.standard_normal(n),
    }
    errors["raw"][100:200] = np.nan
    res = stats.error_block_analysis(errors, rate=100.0)
    tau = res.autocorrelation_samples
    assert tau is not None and 5 <= tau <= 15  # phi = 0.9 -> 10 samples
    assert res.block_length == math.ceil(5 * tau)
    assert res.block_lag1 < 0.2
    length = res.block_length
    valid = np.isfinite(errors["raw"][: n // length * length]).reshape(-1, length).sum(axis=1)
    assert res.n_dropped == int(np.sum(valid < 0.5 * length)) > 0
    assert res.block_means.shape == (n // length - res.n_dropped, 3)
    assert res.friedman.p_value < 1e-10
    assert res.pair("filtered", "raw").p_holm < 1e-10
    assert res.pair("same", "raw").p_holm > 0.01
    assert res.cd.treatments[0] == "filtered"
    text = stats.verdict(res, baseline="raw", quantity="roll error")
    assert text[0].startswith("filtered reduces roll error from 2")
    pair = res.paired_test("filtered", "raw")
    assert (pair.a, pair.b) == ("raw", "filtered")  # in the order of the errors mapping
    assert pair.p_holm < 1e-10 and pair.mean_b < pair.mean_a
    assert res.paired_test("same", "raw").p_holm > 0.01
    length = pair.block_length
    assert f"{pair.n_blocks} blocks of {length} samples ({length / 100:.3g} s)" in text[0]
    assert f"autocorrelation time being {pair.autocorrelation_samples} samples" in text[0]
    assert text[1].startswith("same") and "significant" in text[1]  # no significant difference


def test_error_block_analysis_without_autocorrelation_says_it_is_unsound() -> None:
    rng = np.random.default_rng(3)
    errors = {"a": rng.random(500), "b": rng.random(500)}
    res = stats.error_block_analysis(errors, autocorr=False)
    assert res.block_length == 1 and res.block_means.shape == (500, 2)
    assert any("serially correlated" in note for note in res.notes)


def test_thesis_analysis_verdict_says_what_it_tests() -> None:
    res = stats.thesis_analysis(np.array(ROLL), COLUMNS)
    assert round(res.friedman.statistic, 4) == 39.7436
    text = stats.verdict(res)
    assert "39.7436" in text[0] and "differ" in text[0]
    assert "not which estimate is closer" in text[-1]


@pytest.mark.parametrize(
    ("table", "needle"),
    [
        (np.ones((5,)), "2-D"),
        (np.ones((5, 1)), "at least 2"),
        (np.array([[1.0, np.nan], [2.0, 3.0]]), "block 1, column 2"),
    ],
)
def test_bad_tables(table: np.ndarray, needle: str) -> None:
    with pytest.raises(InputError, match=needle):
        stats.friedman(table)


def _write_table(path, rows, index: bool) -> None:
    lines = [(",".join(['""', *(f'"{c}"' for c in COLUMNS)]) if index else ",".join(COLUMNS))]
    for i, row in enumerate(rows, start=1):
        cells = [f"{v:.6f}" for v in row]
        lines.append(",".join([f'"{i}"', *cells]) if index else ",".join(cells))
    path.write_text("\n".join(lines) + "\n")


def _cli(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="imulab")
    stats_cli.register(parser.add_subparsers(dest="command"))
    args = parser.parse_args(argv)
    return int(args.func(args))


@pytest.mark.parametrize("index", [True, False], ids=["r-rownames", "plain"])
def test_cli_prints_the_thesis_numbers(tmp_path, capsys, index: bool) -> None:
    path = tmp_path / "roll.csv"
    _write_table(path, ROLL, index)
    assert _cli(["stats", str(path)]) == 0
    out = capsys.readouterr().out
    assert "Friedman chi-squared = 39.7436, df = 2, p-value = 2.343e-09" in out
    assert "0.0002685" in out and "0.06526" in out and "2.336e-09" in out
    assert _cli(["stats", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert round(doc["friedman"]["statistic"], 4) == 39.7436
    assert doc["friedman"]["df"] == 2
    assert doc["nemenyi"]["treatments"] == list(COLUMNS)
    p = np.array(doc["nemenyi"]["p_values"])
    assert_allclose([p[1, 0], p[2, 0], p[2, 1]], [0.00027, 0.06526, 2.3e-09], rtol=0.03)
    assert set(doc["average_ranks"]) == set(COLUMNS)


def test_cli_bad_table(tmp_path) -> None:
    path = tmp_path / "bad.csv"
    path.write_text("a,b,c\n1,2,3\n4,x,6\n")
    with pytest.raises(InputError, match=r"column 'b' holds 'x' at line 3"):
        _cli(["stats", str(path)])


def test_cli_through_main(tmp_path, capsys) -> None:
    from imulab.cli import build_parser, main

    build_parser()

    path = tmp_path / "bad.csv"
    path.write_text("a,b\n1,2\n")
    assert main(["stats", str(path)]) == 2
    assert "at least 2 are needed" in capsys.readouterr().err
    _write_table(path, PITCH, index=True)
    assert main(["stats", str(path)]) == 0
    assert "Friedman chi-squared = 46.3077" in capsys.readouterr().out


def test_adjacent_block_correlation_matches_closed_form() -> None:
    # For an exponentially correlated error (time constant T samples), means of adjacent blocks
    # of length s T correlate by (1 - e^-s)^2 / (2 (s - 1 + e^-s)) = 0.123 for s = 5; with 10,000
    # blocks the estimate's standard error is about 0.01.
    rng = np.random.default_rng(21)
    t_const = 20
    x = _ar1(rng, 1_000_000, math.exp(-1.0 / t_const))
    res = stats.error_block_analysis({"a": 5.0 + x, "b": np.zeros_like(x)})
    assert res.autocorrelation_samples in range(t_const - 2, t_const + 3)
    s = res.block_length / t_const  # about 5
    expected = (1 - math.exp(-s)) ** 2 / (2 * (s - 1 + math.exp(-s)))
    assert_allclose(res.block_lag1, expected, atol=0.03)
    assert not any("still correlate" in note for note in res.notes)


def test_paired_blocks_follow_the_difference_not_the_slowest_error() -> None:
    # Two estimators share a slow error (AR(1), phi = 0.999: 1/e time 1,000 samples) and differ
    # by 0.1 deg plus white noise. The common blocks must be long, but the paired difference is
    # white, so its blocks are short and the 0.1 deg difference is found.
    rng = np.random.default_rng(5)
    n = 40_000
    slow = 0.05 * _ar1(rng, n, 0.999)
    errors = {
        "a": 5.0 + slow + rng.standard_normal(n),
        "b": 5.1 + slow + rng.standard_normal(n),
    }
    res = stats.error_block_analysis(errors)
    pair = res.paired_test("a", "b")
    assert res.autocorrelation_samples is not None and res.autocorrelation_samples > 300
    assert pair.autocorrelation_samples is not None and pair.autocorrelation_samples <= 2
    assert pair.n_blocks > 10 * res.block_means.shape[0]
    assert pair.p_holm < 1e-6 and pair.median_difference < 0
    assert_allclose(pair.mean_b - pair.mean_a, 0.1, atol=0.03)
    assert re.match(r"a reduces error from 5\.\d+ to 5\.\d+ deg", stats.verdict(res, "b")[0])


def test_too_few_blocks_says_no_test_is_possible() -> None:
    # Errors with a 1/e time near 200 samples in 3,000: blocks of about 1,000, so 2 to 5 blocks;
    # an exact signed-rank test on m blocks cannot give p below 2^(1-m) >= 0.0625.
    rng = np.random.default_rng(6)
    n = 3_000
    res = stats.error_block_analysis({"a": 50 + _ar1(rng, n, 0.995), "b": 51 + _ar1(rng, n, 0.995)})
    pair = res.paired_test("a", "b")
    assert pair.n_blocks <= 5 and pair.min_p == 2.0 ** (1 - pair.n_blocks)
    text = " ".join(stats.verdict(res, baseline="b"))
    assert f"with {pair.n_blocks} blocks no p below {pair.min_p:.2g} is possible" in text
    assert any("little power" in note for note in res.notes)
