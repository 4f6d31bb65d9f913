"""IEEE noise terms fitted to the Allan variance (docs/algorithms.md, "Noise fit")."""

from __future__ import annotations

import math

import numpy as np
import pytest
import yaml

from imulab.core.allan import AllanResult, allan_deviation
from imulab.core.kalibr import kalibr_yaml
from imulab.core.noise import (
    NoiseParameters,
    arw_deg_per_sqrt_h,
    bias_deg_per_h,
    fit_noise,
)
from imulab.errors import InputError

LN2_PI = 2.0 * math.log(2.0) / math.pi


def white_plus_rrw(n: int, fs: float, white: float, rrw: float, seed: int) -> np.ndarray:
    """Rate samples: white noise of density N plus a rate random walk of density K (discrete
    sigma N sqrt(fs) and step K / sqrt(fs))."""
    rng = np.random.default_rng(seed)
    y = white * math.sqrt(fs) * rng.standard_normal(n)
    y += np.cumsum(rrw / math.sqrt(fs) * rng.standard_normal(n))
    return y


def no_spurious_bias(p: NoiseParameters, tau: np.ndarray) -> bool:
    """What "no spurious bias instability" means here: B is None, or its term is below 5 % of
    the fitted AVAR at every tau (it would move no ADEV value by more than 2.5 %)."""
    if p.bias_instability is None:
        return True
    b_term = p.term_adev("bias_instability", tau)
    assert b_term is not None
    return bool(np.all(b_term**2 < 0.05 * p.adev_model(tau) ** 2))


def test_recovers_white_and_random_walk_on_1e7_samples() -> None:
    # N = 0.01, K = 1e-4 at 100 Hz, 1e7 samples (27.8 h). N is fixed by the short taus: 1 %
    # (a Monte Carlo of 32 seeds at the same record length / crossover ratio gave a spread of
    # 0.06 %). K rests on the taus above the N/K crossover (sqrt(3) N / K = 173 s) only: the
    # same Monte Carlo gave a K spread of 6.8 % (1 sigma) around a mean of -0.5 %, so a single
    # draw is checked at 3 sigma (21 %), not at 1 %, which no fit reaches from one such log.
    # (That Monte Carlo found a bias instability term in 1 of 32 seeds, at 11 % of AVAR.)
    fs, n_true, k_true = 100.0, 0.01, 1e-4
    y = white_plus_rrw(10_000_000, fs, n_true, k_true, seed=20240612)
    r = allan_deviation(y, fs)
    p = fit_noise(r)
    assert isinstance(p.white, float) and isinstance(p.random_walk, float)
    assert p.white == pytest.approx(n_true, rel=0.01)
    assert p.random_walk == pytest.approx(k_true, rel=0.21)
    assert no_spurious_bias(p, r.tau)
    assert p.quantization is None and p.reasons["quantization"][0]
    assert p.white_discrete == pytest.approx(p.white * 10.0, rel=1e-15)
    assert p.random_walk_discrete == pytest.approx(p.random_walk / 10.0, rel=1e-15)


def test_random_walk_estimate_is_unbiased_over_seeds() -> None:
    # Same N/K crossover to record length ratio as above (T / 173 s = 578) on 1e6 samples:
    # the mean over 8 seeds must be within 3 standard errors (3 * 6.8 % / sqrt 8 = 7.2 %),
    # every N within 0.5 % (8 sigma), and none of these seeds may show a bias instability.
    fs, n_true, k_true = 100.0, 0.01, 1e-3
    ks, ns = [], []
    for seed in range(8):
        r = allan_deviation(white_plus_rrw(1_000_000, fs, n_true, k_true, seed), fs)
        p = fit_noise(r)
        assert isinstance(p.white, float) and isinstance(p.random_walk, float)
        assert no_spurious_bias(p, r.tau)
        ks.append(p.random_walk / k_true - 1.0)
        ns.append(p.white / n_true - 1.0)
    assert abs(np.mean(ks)) < 0.072
    assert np.max(np.abs(ns)) < 0.005


def exact_result(tau: np.ndarray, coeffs: np.ndarray, fs: float, edf: float) -> AllanResult:
    """An AllanResult whose AVAR is the model exactly (an invariant for the fit)."""
    avar = (tau[:, None] ** np.array([-2.0, -1.0, 0.0, 1.0, 2.0])) @ coeffs
    adev = np.sqrt(avar)
    m = np.round(tau * fs).astype(np.int64)
    e = np.full(tau.shape, edf)
    return AllanResult(
        tau=tau,
        m=m,
        adev=adev,
        lo=adev * 0.9,
        hi=adev * 1.1,
        n_terms=np.full(tau.shape, 1000, dtype=np.int64),
        edf=e,
        alpha=np.zeros(tau.shape, dtype=np.int64),
        fs=fs,
        n=10**9,
    )


def test_exact_five_term_model_is_recovered() -> None:
    q, n, b, k, r = 2e-4, 3e-3, 5e-4, 2e-5, 1e-7
    coeffs = np.array([3 * q * q, n * n, LN2_PI * b * b, k * k / 3, r * r / 2])
    tau = 0.01 * 2.0 ** np.arange(28)
    p = fit_noise(exact_result(tau, coeffs, 100.0, edf=1e4))
    got = [p.quantization, p.white, p.bias_instability, p.random_walk, p.rate_ramp]
    assert all(v is not None for v in got), p.reasons
    np.testing.assert_allclose(got, [q, n, b, k, r], rtol=1e-6)
    exact = np.sqrt((tau[:, None] ** np.array([-2.0, -1.0, 0.0, 1.0, 2.0])) @ coeffs)
    np.testing.assert_allclose(p.adev_model(tau), exact, rtol=1e-6)
    lines = [p.term_adev(name, tau) for name in ("quantization", "white", "bias_instability")]
    lines += [p.term_adev("random_walk", tau), p.term_adev("rate_ramp", tau)]
    total = sum(line**2 for line in lines if line is not None)
    np.testing.assert_allclose(np.sqrt(total), p.adev_model(tau), rtol=1e-12)


def test_short_log_says_why_random_walk_and_bias_are_missing() -> None:
    # 200 s at 100 Hz of white + RRW with the crossover at 173 s: taus reach only 81.9 s.
    fs = 100.0
    r = allan_deviation(white_plus_rrw(20_000, fs, 0.01, 1e-4, seed=1), fs)
    p = fit_noise(r)
    assert p.white == pytest.approx(0.01, rel=0.02)
    assert p.random_walk is None and p.random_walk_discrete is None
    assert p.bias_instability is None
    for term in ("random_walk", "bias_instability"):
        reason = p.reasons[term][0]
        assert reason is not None and "not identifiable from this log: needs tau >=" in reason
        needed = float(reason.split("needs tau >= ")[1].split(" s")[0])
        assert needed > r.tau[-1]
    assert p.reasons["white"] == (None,)
    assert not any(isinstance(v, float) and math.isnan(v) for v in vars(p).values())


def test_two_dimensional_input_gives_per_axis_tuples() -> None:
    fs = 100.0
    y = np.stack(
        [white_plus_rrw(200_000, fs, s, 1e-3, seed=i) for i, s in enumerate((0.01, 0.02, 0.03))],
        axis=1,
    )
    p = fit_noise(allan_deviation(y, fs))
    assert isinstance(p.white, tuple) and len(p.white) == 3
    np.testing.assert_allclose(p.white, [0.01, 0.02, 0.03], rtol=0.02)
    assert p.axis("white") == p.white and p.n_axes == 3
    assert isinstance(p.white_discrete, tuple)
    np.testing.assert_allclose(p.white_discrete, np.array(p.white) * 10.0, rtol=1e-15)
    assert len(p.reasons["random_walk"]) == 3
    assert p.adev_model(np.array([1.0, 10.0])).shape == (2, 3)


def test_unit_helpers() -> None:
    one_deg_sqrt_h = math.radians(1.0) / 60.0  # 1 deg/sqrt(h) in rad/s/sqrt(Hz)
    assert arw_deg_per_sqrt_h(one_deg_sqrt_h) == pytest.approx(1.0, rel=1e-14)
    assert bias_deg_per_h(math.radians(1.0) / 3600.0) == pytest.approx(1.0, rel=1e-14)
    assert arw_deg_per_sqrt_h((one_deg_sqrt_h, None)) == pytest.approx((1.0, None))
    assert bias_deg_per_h(None) is None


def test_kalibr_yaml_uses_the_max_over_axes() -> None:
    fs = 100.0

    def three_axes(sigmas: tuple[float, ...], rrw: float, seed: int) -> NoiseParameters:
        cols = [white_plus_rrw(400_000, fs, s, rrw, seed + i) for i, s in enumerate(sigmas)]
        return fit_noise(allan_deviation(np.stack(cols, axis=1), fs))

    acc = three_axes((0.02, 0.03, 0.025), 1e-3, 0)
    gyr = three_axes((0.001, 0.002, 0.0015), 2e-4, 9)
    text = kalibr_yaml(acc, gyr, fs)
    doc = yaml.safe_load(text)
    assert doc["accelerometer_noise_density"] == pytest.approx(max(acc.axis("white")), rel=1e-6)
    assert doc["gyroscope_noise_density"] == pytest.approx(max(gyr.axis("white")), rel=1e-6)
    assert doc["accelerometer_random_walk"] == pytest.approx(
        max(v for v in acc.axis("random_walk") if v is not None), rel=1e-6
    )
    assert doc["gyroscope_random_walk"] > 0 and doc["update_rate"] == 100.0
    assert "MAXIMUM over the identified axes" in text


def test_kalibr_yaml_refuses_missing_terms_and_bad_rate() -> None:
    fs = 100.0
    short = fit_noise(allan_deviation(white_plus_rrw(20_000, fs, 0.01, 1e-4, seed=1), fs))
    with pytest.raises(InputError, match="random walk: not identifiable from this log"):
        kalibr_yaml(short, short, fs)
    with pytest.raises(InputError, match="rate"):
        kalibr_yaml(short, short, 0.0)


def test_too_few_taus_is_an_input_error() -> None:
    r = allan_deviation(np.arange(9.0) ** 2, 1.0)  # m = 1, 2, 4: three taus is the minimum
    fit_noise(r)
    r2 = allan_deviation(np.arange(6.0), 1.0)  # m = 1, 2
    with pytest.raises(InputError, match="too few taus"):
        fit_noise(r2)


def test_motion_index_separates_static_from_moving_logs():
    # Closed form: for white noise the spread equals the second-difference floor (index ~1); a
    # 1 rad/s rotation on top of 0.01 rad/s noise is ~70x the floor (std of a sine / 0.01).
    from imulab.core.noise_floor import MOTION_INDEX_LIMIT, motion_index, motion_note

    rng = np.random.default_rng(2)
    fs, n = 100.0, 20_000
    static = 0.01 * rng.standard_normal((n, 3))
    t = np.arange(n) / fs
    moving = static + np.column_stack([np.sin(2 * np.pi * 0.2 * t), 0 * t, 0 * t])
    assert motion_index(static) == pytest.approx(1.0, rel=0.05)
    assert motion_index(moving) == pytest.approx(np.sqrt(0.5) / 0.01, rel=0.05)
    assert motion_note(static) is None
    note = motion_note(moving)
    assert note is not None and "moves" in note and motion_index(moving) > MOTION_INDEX_LIMIT


@pytest.mark.parametrize("n", [3, 1000, 4096, 4097, 10_001])
def test_motion_index_parts_match_their_numpy_forms(n: int) -> None:
    """Oracles: the blockwise standard deviation (BLAS column sums, blocks of 4,096 rows here)
    is numpy's std over axis 0, and the white-noise variance is the textbook
    (1.4826 MAD)^2 / 6 with numpy's medians over axis 0, exactly."""
    from imulab.core.noise_floor import _blockwise_std, _white_variance

    rng = np.random.default_rng(n)
    y = 9.81 + 0.01 * rng.standard_normal((n, 3))  # an offset far above the spread
    np.testing.assert_allclose(_blockwise_std(y, block=4096), y.std(axis=0), rtol=1e-9)
    d2 = np.diff(y, n=2, axis=0)
    mad = np.median(np.abs(d2 - np.median(d2, axis=0)), axis=0)
    np.testing.assert_array_equal(_white_variance(d2), (1.4826 * mad) ** 2 / 6.0)


def test_motion_index_of_the_shortest_logs_and_one_axis() -> None:
    """The noise floor leaves its second differences as they were: with one difference (n = 3)
    the MAD is 0 and the index falls back to their RMS (the old code's values, 0.6667 and
    0.5774); a 1-d log is its one column; second_difference_noise takes (n,) too."""
    from imulab.core.noise_floor import _white_variance, motion_index, second_difference_noise

    y = np.array([[0.0, 1.0, 2.0], [1.0, 0.0, 5.0], [0.0, 2.0, 1.0]])
    assert motion_index(y) == pytest.approx(2.0 / 3.0, rel=1e-12)
    assert motion_index(y[:, 0]) == pytest.approx(0.5773502691896258, rel=1e-12)
    for d2 in (np.arange(5.0).reshape(5, 1), np.asfortranarray(np.arange(15.0).reshape(5, 3))):
        before = d2.copy()
        _white_variance(d2)
        np.testing.assert_array_equal(d2, before)
    x = np.random.default_rng(5).standard_normal(1000)
    assert second_difference_noise(x).shape == ()
    assert second_difference_noise(x) == second_difference_noise(x[:, None])[0]
