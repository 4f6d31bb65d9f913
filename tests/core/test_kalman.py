"""Tests of imulab.core.kalman against the thesis's printed values, closed forms and the numpy
matrix-form twins in tests/core/oracles.py."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import oracles as ref
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from numpy.testing import assert_allclose, assert_array_equal
from shareddata import needs_shared, shared_file

from imulab import _core
from imulab.core import kalman as kf
from imulab.core import noise as noise_mod
from imulab.core.log import ImuLog
from imulab.core.noise_floor import second_difference_noise
from imulab.errors import InputError

# Thesis (Watson 2013), section 2.5, Table 1: 10 accelerometer
# samples (m/s^2), and the figures it prints for them in step 3.
TABLE_1 = np.array(
    [
        [-0.190973, -1.272889, 9.984118],
        [-0.325428, -1.121848, 9.148174],
        [-0.365260, -1.300650, 9.741512],
        [-0.046451, -1.168626, 10.155087],
        [-0.461998, -1.277231, 8.712486],
        [-0.143435, -1.183624, 9.752558],
        [-0.125789, -1.303661, 10.121568],
        [-0.354229, -1.162578, 9.002630],
        [-0.222526, -1.404692, 10.049624],
        [-0.390378, -1.269044, 10.140668],
    ]
)
THESIS_SIGMA = [0.170533, 0.107733, 0.655225]
THESIS_SIGMA_ERR = [0.041360, 0.026129, 0.158915]


def truncate6(values: np.ndarray) -> np.ndarray:
    """The thesis prints 6 decimals truncated toward zero (0.1705336 prints as 0.170533)."""
    return np.trunc(np.asarray(values) * 1e6) / 1e6


def random_walk_data(n: int, k: int, seed: int, step: float = 0.01, noise: float = 0.1):
    rng = np.random.default_rng(seed)
    truth = np.cumsum(rng.normal(0.0, step, (n, k)), axis=0) + rng.normal(0.0, 1.0, k)
    return truth, truth + rng.normal(0.0, noise, (n, k))


# ----------------------------------------------------------------------- thesis preset


def test_thesis_table1_sigma_and_sigma_err_match_printed_values():
    sigma, sigma_err, n_used = kf.thesis_sigma(TABLE_1)
    assert n_used == 9  # "se decide tomar el 90% de las mediciones": 9 of the 10
    assert_array_equal(truncate6(sigma), THESIS_SIGMA)
    assert_array_equal(truncate6(sigma_err), THESIS_SIGMA_ERR)
    # Rounding (instead of truncating) would print 0.170534, 0.655226 and 0.158916.
    assert np.round(sigma[0], 6) != THESIS_SIGMA[0]
    # All 10 samples, or n = 10 in sqrt(2 n - 1), would not give the printed figures.
    d10 = np.diff(TABLE_1, axis=0)
    assert truncate6(np.sqrt(np.sum(d10**2, axis=0) / 18))[0] != THESIS_SIGMA[0]
    assert truncate6(sigma / math.sqrt(19))[0] != THESIS_SIGMA_ERR[0]
    # Independent oracle for sigma: allantools' overlapping ADEV at tau0 on the same 9 samples.
    allantools = pytest.importorskip("allantools")
    for j in range(3):
        _, adev, _, _ = allantools.oadev(TABLE_1[:9, j], rate=1.0, data_type="freq", taus=[1.0])
        assert_allclose(sigma[j], adev[0], rtol=1e-13)


def test_thesis_tuning_matrices():
    tuning = kf.thesis_tuning(TABLE_1, 100.0, "acc")
    assert tuning.r.shape == tuning.q.shape == tuning.p0.shape == (3, 3)
    assert_array_equal(truncate6(np.diag(tuning.r)), THESIS_SIGMA)
    assert_array_equal(truncate6(np.diag(tuning.q)), THESIS_SIGMA_ERR)
    assert_array_equal(tuning.r, np.diag(np.diag(tuning.r)))
    assert_allclose(np.diag(tuning.p0), [1e-6] * 3, rtol=1e-15)  # pAcel, step 4
    assert_allclose(np.diag(kf.thesis_tuning(TABLE_1, 100.0, "gyr").p0), [0.0064] * 3, rtol=1e-15)
    assert_allclose(np.diag(kf.thesis_tuning(TABLE_1, 100.0, "mag").p0), [0.0081] * 3, rtol=1e-15)
    # The thesis's arithmetic makes lambda = Q / R = 1 / sqrt(2 n_used - 1) on every axis.
    assert_allclose(np.diag(tuning.q) / np.diag(tuning.r), 1 / math.sqrt(17), rtol=1e-14)


def test_thesis_first_filtered_sample_is_the_first_measurement():
    tuning = kf.thesis_tuning(TABLE_1, 100.0, "acc")
    res = kf.kalman_filter(TABLE_1, 100.0, np.diag(tuning.q), np.diag(tuning.r), p0=tuning.p0)
    # x_0 = y_0 (thesis step 5). The thesis prints accFiltradas = [-0.190973, -1.272889,
    # 9.984117] and pAcel = diag(2e-6, 1e-6, 3.1e-5) for that step; neither follows from its
    # stated equations with x_0 = y_0 (z would print 9.984118, P would stay P0), so they are
    # not used as test vectors.
    assert_array_equal(res.x[0], TABLE_1[0])
    assert_array_equal(res.p[0], np.diag(tuning.p0))


def test_thesis_gain_at_broad_length_matches_algorithms_md():
    # docs/algorithms.md: at n = 53,000 samples, K_ss = 0.055, 2.6 Hz at 285 Hz, 17 lag.
    n_used = 53_000 * 9 // 10
    k_ss, lag, fc = kf.steady_state(1.0 / math.sqrt(2 * n_used - 1), 1.0, 285.0)
    assert round(k_ss, 3) == 0.055
    assert round(fc, 1) == 2.6
    assert round(lag) == 17


# ------------------------------------------------------------------ twins (matrix form)


@pytest.mark.parametrize("given_x0", [False, True])
def test_random_walk_filter_and_smoother_equal_matrix_twin(given_x0):
    _, y = random_walk_data(600, 3, seed=1)
    q = np.array([1e-4, 3e-3, 2e-5])
    r = np.array([1e-2, 4e-2, 2.5e-3])
    p0 = np.array([1e-6, 0.0064, 0.5])
    x0 = np.array([0.3, -0.2, 1.0]) if given_x0 else None
    res = kf.kalman_filter(y, 200.0, q, r, x0=x0, p0=p0)
    f, h, qm, rm, pm = ref.random_walk_matrices(q, r, p0)
    xs, ps = ref.kalman_reference(y, f, h, qm, rm, pm, x_init=x0)
    assert_allclose(res.x, xs, rtol=1e-12, atol=1e-14)
    assert_allclose(res.p, np.diagonal(ps, axis1=1, axis2=2), rtol=1e-12)
    # The matrix form's covariance stays diagonal: the scalar form is the thesis's filter.
    off = ps - np.einsum("nij,ij->nij", ps, np.eye(3))
    assert np.max(np.abs(off)) == 0.0
    sm = kf.rts_smooth(y, 200.0, q, r, x0=x0, p0=p0)
    xss, pss = ref.rts_reference(xs, ps, f, qm)
    assert_allclose(sm.x, xss, rtol=1e-12, atol=1e-14)
    assert_allclose(sm.p, np.diagonal(pss, axis1=1, axis2=2), rtol=1e-11)
    assert sm.smoothed and not res.smoothed


def test_constant_velocity_filter_and_smoother_equal_matrix_twin():
    _, y = random_walk_data(400, 2, seed=2)
    fs = 100.0
    q = np.array([0.5, 20.0])
    r = np.array([1e-2, 3e-2])
    p0 = np.array([1e-2, 1.0])
    res = kf.kalman_filter(y, fs, q, r, p0=p0, model="constant-velocity")
    p0v = 2.0 * r * fs * fs  # the facade's documented velocity prior
    f, h, qm, rm, pm = ref.constant_velocity_matrices(q, r, p0, p0v, 1.0 / fs)
    xs, ps = ref.kalman_reference(y, f, h, qm, rm, pm)
    assert_allclose(res.x, xs[:, 0::2], rtol=1e-12, atol=1e-13)
    assert res.v is not None
    assert_allclose(res.v, xs[:, 1::2], rtol=1e-10, atol=1e-11)
    assert_allclose(res.p, ps[:, 0::2, 0::2].diagonal(axis1=1, axis2=2), rtol=1e-12)
    sm = kf.rts_smooth(y, fs, q, r, p0=p0, model="constant-velocity")
    xss, pss = ref.rts_reference(xs, ps, f, qm)
    assert_allclose(sm.x, xss[:, 0::2], rtol=1e-10, atol=1e-12)
    assert_allclose(sm.p, pss[:, 0::2, 0::2].diagonal(axis1=1, axis2=2), rtol=1e-9)


# --------------------------------------------------------------------------- chunking


@pytest.mark.parametrize("model", ["random-walk", "constant-velocity"])
def test_chunked_equals_one_shot(model):
    _, y = random_walk_data(5000, 3, seed=3)
    q, r = [1e-4, 2e-4, 5e-5], [1e-2, 2e-2, 5e-3]
    one = kf.kalman_filter(y, 100.0, q, r, model=model)
    seen: list[float] = []
    chunked = kf.kalman_filter(y, 100.0, q, r, model=model, chunk_rows=777, progress=seen.append)
    # Bit-identical (stronger than the 1e-15 relative asked for): the state is carried exactly.
    assert_array_equal(chunked.x, one.x)
    assert_array_equal(chunked.p, one.p)
    assert len(seen) == math.ceil(5000 / 777) and seen == sorted(seen) and seen[-1] == 1.0
    sm_one = kf.rts_smooth(y, 100.0, q, r, model=model)
    sm_chunked = kf.rts_smooth(y, 100.0, q, r, model=model, chunk_rows=999)
    assert_array_equal(sm_chunked.x, sm_one.x)
    assert_array_equal(sm_chunked.p, sm_one.p)


@settings(max_examples=30, deadline=None)
@given(
    n=st.integers(1, 400),
    k=st.integers(1, 5),
    chunk=st.integers(1, 450),
    model=st.sampled_from(kf.MODELS),
    seed=st.integers(0, 2**32 - 1),
)
def test_any_chunking_is_bit_identical(n, k, chunk, model, seed):
    rng = np.random.default_rng(seed)
    y = rng.normal(size=(n, k))
    q = rng.uniform(0.0, 1.0, k)
    r = rng.uniform(0.01, 1.0, k)
    one = kf.rts_smooth(y, 50.0, q, r, model=model)
    chunked = kf.rts_smooth(y, 50.0, q, r, model=model, chunk_rows=chunk)
    assert_array_equal(chunked.x, one.x)
    assert_array_equal(chunked.p, one.p)


def test_progress_false_cancels():
    _, y = random_walk_data(3000, 3, seed=4)
    calls: list[float] = []

    def stop_after_two(fraction: float) -> bool:
        calls.append(fraction)
        return len(calls) < 2

    with pytest.raises(kf.Cancelled):
        kf.kalman_filter(y, 100.0, 1e-4, 1e-2, progress=stop_after_two, chunk_rows=500)
    assert len(calls) == 2
    with pytest.raises(kf.Cancelled):
        kf.rts_smooth(y, 100.0, 1e-4, 1e-2, progress=lambda f: f < 0.6, chunk_rows=500)


# ------------------------------------------------------------------------ closed forms


@pytest.mark.parametrize("lam", [1e-6, 1e-3, 0.1, 1.0, 30.0])
def test_steady_state_gain_matches_closed_form(lam):
    r = 0.04
    q = lam * r
    rng = np.random.default_rng(5)
    y = rng.normal(0.0, 0.2, (20_000, 1))
    res = kf.kalman_filter(y, 100.0, q, r, p0=10.0)
    k_ss, lag, _ = kf.steady_state(q, r, 100.0)
    p_pred = res.p[-1, 0] + q
    assert_allclose(p_pred / (p_pred + r), k_ss, rtol=1e-12)  # K = P' / (P' + R)
    assert_allclose(res.p[-1, 0], k_ss * r, rtol=1e-12)  # P = (1 - K) P' = K R
    assert_allclose(lag, (1 - k_ss) / k_ss, rtol=1e-15)
    assert_allclose(float(res.k_ss[0]), k_ss, rtol=1e-15)


@pytest.mark.parametrize("cutoff", [0.5, 5.0, 20.0, 80.0])
def test_cutoff_formula_is_the_minus_3db_point(cutoff):
    signal = pytest.importorskip("scipy.signal")
    from scipy.optimize import brentq

    fs = 200.0
    lam = kf.lambda_for_cutoff(cutoff, fs)
    k_ss, _, fc = kf.steady_state(lam, 1.0, fs)
    assert_allclose(fc, cutoff, rtol=1e-12)  # inverse round trip

    # The steady-state filter is the exponential average b = [K], a = [1, -(1 - K)].
    def gain_db(f: float) -> float:
        _, hresp = signal.freqz([k_ss], [1.0, -(1.0 - k_ss)], worN=[f], fs=fs)
        return 20.0 * math.log10(abs(hresp[0])) + 10.0 * math.log10(2.0)

    assert_allclose(brentq(gain_db, 1e-6, fs / 2 - 1e-9, xtol=1e-12), cutoff, rtol=1e-9)
    # And the C filter itself, driven at the cutoff, passes 1/sqrt(2) of the amplitude.
    t = np.arange(40_000) / fs
    y = np.sin(2 * np.pi * cutoff * t)[:, None]
    x = kf.kalman_filter(y, fs, lam, 1.0, x0=0.0, p0=k_ss).x[20_000:, 0]
    amp = math.sqrt(2.0 * np.mean(x * x))
    assert_allclose(amp, 1 / math.sqrt(2), rtol=2e-3)


def test_cutoff_is_infinite_when_gain_never_reaches_minus_3db():
    k_ss, _, fc = kf.steady_state(10.0, 1.0, 100.0)
    assert k_ss > 2 * math.sqrt(2) - 2 and math.isinf(fc)
    with pytest.raises(InputError, match="cutoff_hz"):
        kf.lambda_for_cutoff(60.0, 100.0)


def test_random_walk_lag_on_a_ramp_and_constant_velocity_has_none():
    fs, slope = 100.0, 0.3  # unit per sample
    y = (slope * np.arange(20_000))[:, None] + 1.0
    q, r = 1e-3, 1e-2
    rw = kf.kalman_filter(y, fs, q, r)
    k_ss, lag, _ = kf.steady_state(q, r, fs)
    assert_allclose(y[-1, 0] - rw.x[-1, 0], slope * lag, rtol=1e-9)  # lag (1 - K) / K samples
    cv = kf.kalman_filter(y, fs, q, r, model="constant-velocity")
    assert abs(y[-1, 0] - cv.x[-1, 0]) < 1e-9 * y[-1, 0]
    assert cv.v is not None
    assert_allclose(cv.v[-1, 0], slope * fs, rtol=1e-9)
    assert cv.lag_samples[0] == 0.0


def test_constant_velocity_steady_state_against_dare_and_freqz():
    from scipy.linalg import solve_discrete_are
    from scipy.optimize import brentq
    from scipy.signal import freqz, ss2tf

    fs, dt = 100.0, 0.01
    q = np.array([1e-2, 2.0, 500.0])
    r = np.array([1e-2, 2e-2, 5e-3])
    res = kf.kalman_filter(np.zeros((10, 3)), fs, q, r, model="constant-velocity")
    f = np.array([[1.0, dt], [0.0, 1.0]])
    h = np.array([[1.0, 0.0]])
    for j in range(3):
        qm = q[j] * np.array([[dt**3 / 3, dt**2 / 2], [dt**2 / 2, dt]])
        pp = solve_discrete_are(f.T, h.T, qm, np.array([[r[j]]]))
        gain = pp @ h.T / (pp[0, 0] + r[j])
        assert_allclose(res.k_ss[j], gain[0, 0], rtol=1e-12)
        # Steady-state filter x_t = (I - K H) F x_{t-1} + K y_t, output the position.
        a_ss = (np.eye(2) - gain @ h) @ f
        b, a = ss2tf(a_ss, gain, h @ a_ss, gain[:1], input=0)

        def db3(freq: float, b=b, a=a) -> float:
            _, resp = freqz(b[0], a, worN=[freq], fs=fs)
            return abs(resp[0]) - 1 / math.sqrt(2)

        # The first crossing below -3 dB (the response peaks above 1 first).
        grid = np.linspace(1e-3, fs / 2, 5000)
        first = next(i for i, fr in enumerate(grid) if db3(fr) <= 0)
        fc = brentq(db3, grid[first - 1], grid[first], xtol=1e-12)
        assert_allclose(res.cutoff_hz[j], fc, rtol=1e-6)


def test_rts_reduces_error_against_truth():
    truth, y = random_walk_data(50_000, 3, seed=6, step=0.01, noise=0.1)
    q, r = 0.01**2, 0.1**2  # the true model
    filt = kf.kalman_filter(y, 100.0, q, r)
    smooth = kf.rts_smooth(y, 100.0, q, r)
    rmse_f = np.sqrt(np.mean((filt.x - truth) ** 2))
    rmse_s = np.sqrt(np.mean((smooth.x - truth) ** 2))
    # With the true q and r both estimates are consistent: their RMSE against truth matches
    # their own steady-state variance, and the smoother's is clearly smaller.
    assert rmse_s < 0.8 * rmse_f
    # Closed form of the steady-state reduction at lambda = 0.01 (see the next test): 27.6 %.
    k_ss, _, _ = kf.steady_state(q, r, 100.0)
    p, pp = k_ss * r, k_ss * r + q
    g = p / pp
    reduction = 1.0 - math.sqrt((p - g * g * pp) / (1 - g * g) / p)
    assert_allclose(1.0 - rmse_s / rmse_f, reduction, rtol=0.03)
    assert_allclose(rmse_f, math.sqrt(filt.p[-1, 0]), rtol=0.03)
    assert_allclose(rmse_s, math.sqrt(np.median(smooth.p[:, 0])), rtol=0.03)


def test_smoothed_variance_steady_state_closed_form():
    # Random walk: at steady state Ps = P + G^2 (Ps - P') with Ps = Ps, so
    # Ps = (P - G^2 P') / (1 - G^2), G = P / P'.
    q, r = 1e-3, 1e-2
    y = np.random.default_rng(7).normal(size=(4000, 1))
    sm = kf.rts_smooth(y, 100.0, q, r)
    k_ss, _, _ = kf.steady_state(q, r, 100.0)
    p = k_ss * r
    pp = p + q
    g = p / pp
    assert_allclose(sm.p[2000, 0], (p - g * g * pp) / (1 - g * g), rtol=1e-12)


# ------------------------------------------------------------------------- bad inputs


def test_bad_parameters_raise_input_error():
    y = np.zeros((10, 3))
    with pytest.raises(InputError, match="r: must be > 0"):
        kf.kalman_filter(y, 100.0, 1e-3, 0.0)
    with pytest.raises(InputError, match="r: must be > 0"):
        kf.kalman_filter(y, 100.0, 1e-3, [1.0, -1.0, 1.0])
    with pytest.raises(InputError, match="q: must be >= 0"):
        kf.kalman_filter(y, 100.0, -1e-3, 1.0)
    with pytest.raises(InputError, match="q: expected a number or 3 values"):
        kf.kalman_filter(y, 100.0, [1e-3, 1e-3], 1.0)
    with pytest.raises(InputError, match="fs"):
        kf.kalman_filter(y, 0.0, 1e-3, 1.0)
    with pytest.raises(InputError, match="model"):
        kf.kalman_filter(y, 100.0, 1e-3, 1.0, model="ukf")  # type: ignore[arg-type]
    with pytest.raises(InputError, match="x0"):
        kf.kalman_filter(y, 100.0, 1e-3, 1.0, x0=[1.0, 2.0])
    with pytest.raises(InputError, match="diagonal"):
        kf.kalman_filter(y, 100.0, np.ones((3, 3)), 1.0)
    with pytest.raises(InputError, match="sensor"):
        kf.thesis_tuning(y, 100.0, "baro")


def test_bad_samples_raise_input_error_naming_the_place():
    y = np.ones((10, 3))
    y[7, 2] = np.nan
    with pytest.raises(InputError, match="row 7, column 2"):
        kf.kalman_filter(y, 100.0, 1e-3, 1.0)
    # Found by the C filter in a later chunk, reported at its absolute row, for both models.
    for model in kf.MODELS:
        with pytest.raises(InputError, match="value inf at row 7, column 2"):
            y[7, 2] = np.inf
            kf.rts_smooth(y, 100.0, 1e-3, 1.0, model=model, chunk_rows=3)
    with pytest.raises(InputError, match=r"shape \(n, k\)"):
        kf.kalman_filter(np.ones((4, 3, 2)), 100.0, 1e-3, 1.0)
    with pytest.raises(InputError, match="no samples"):
        kf.kalman_filter(np.ones((0, 3)), 100.0, 1e-3, 1.0)
    with pytest.raises(InputError, match="columns"):
        kf.kalman_filter(np.ones((5, 17)), 100.0, 1e-3, 1.0)
    with pytest.raises(InputError, match="dtype"):
        kf.kalman_filter(np.array([["a", "b"]]), 100.0, 1e-3, 1.0)
    with pytest.raises(InputError, match="at least 3 samples"):
        kf.thesis_tuning(np.ones((2, 3)), 100.0, "acc")


def test_float32_is_widened_exactly_by_the_facade():
    y32 = np.random.default_rng(8).normal(size=(100, 3)).astype(np.float32)
    a = kf.kalman_filter(y32, 100.0, 1e-3, 1e-2).x
    b = kf.kalman_filter(y32.astype(np.float64), 100.0, 1e-3, 1e-2).x
    assert_array_equal(a, b)


def test_axis_limit_matches_the_c_core():
    # kalman.MAX_AXES mirrors IMU_KF_MAX_AXES in csrc/include/imucore/kf.h.
    q = np.full(kf.MAX_AXES + 1, 1e-3)
    state = np.zeros((2, kf.MAX_AXES + 1))
    y = np.zeros((4, kf.MAX_AXES + 1))
    with pytest.raises(ValueError, match=f"y: expected 1 to {kf.MAX_AXES} columns"):
        _core.kf_rw_run(y, q, q, q, state, False, None, None)
    res = kf.kalman_filter(np.ones((4, kf.MAX_AXES)), 100.0, 1e-3, 1.0)
    assert_array_equal(res.x, 1.0)


def test_binding_is_strict():
    y = np.zeros((10, 3))
    q = np.full(3, 1e-3)
    r = np.ones(3)
    state = np.zeros((2, 3))
    with pytest.raises(TypeError, match="y: expected dtype float64"):
        _core.kf_rw_run(y.astype(np.float32), q, r, r, state, False, None, None)
    with pytest.raises(TypeError, match="y: expected a C-contiguous"):
        _core.kf_rw_run(np.zeros((10, 6))[:, ::2], q, r, r, state, False, None, None)
    with pytest.raises(ValueError, match=r"q: expected shape \(3,\)"):
        _core.kf_rw_run(y, q[:2], r, r, state, False, None, None)
    with pytest.raises(ValueError, match=r"state: expected shape \(2, 3\)"):
        _core.kf_rw_run(y, q, r, r, np.zeros((3, 3)), False, None, None)
    with pytest.raises(ValueError, match=r"out_x: expected shape \(10, 3\)"):
        _core.kf_rw_run(y, q, r, r, state, False, np.empty((9, 3)), None)
    with pytest.raises(TypeError, match="out_p: expected a C-contiguous writable"):
        ro = np.empty((10, 3))
        ro.setflags(write=False)
        _core.kf_rw_run(y, q, r, r, state, False, None, ro)
    with pytest.raises(ValueError, match="imu_kf_rw_run: a parameter is out of its domain"):
        _core.kf_rw_run(y, q, np.zeros(3), r, state, False, None, None)
    bad = y.copy()
    bad[3, 1] = np.inf
    state[:] = [[1.0, 2.0, 3.0], [0.1, 0.2, 0.3]]
    with pytest.raises(ValueError, match="imu_kf_rw_run: an input value is NaN or infinite"):
        _core.kf_rw_run(bad, q, r, r, state, True, None, None)
    assert_array_equal(state, [[1.0, 2.0, 3.0], [0.1, 0.2, 0.3]])  # untouched on failure
    with pytest.raises(ValueError, match="x: expected at least 1 row"):
        _core.kf_rw_smooth(np.zeros((0, 3)), np.zeros((0, 3)), q, np.zeros((0, 3)), None)
    with pytest.raises(TypeError, match="out_x"):
        _core.kf_rw_smooth(y, y, q, None, None)
    with pytest.raises(ValueError, match=r"state: expected shape \(5, 3\)"):
        _core.kf_cv_run(y, 0.01, q, r, r, r, state, False, None, None, None, None, None)
    with pytest.raises(ValueError, match=r"pvv: expected shape \(10, 3\)"):
        _core.kf_cv_smooth(0.01, q, y.copy(), y.copy(), y.copy(), y.copy(), np.zeros((9, 3)))


# -------------------------------------------------------------------------- filter_log


def make_log(n: int = 4000, fs: float = 100.0, seed: int = 9, mag: bool = True) -> ImuLog:
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    acc = np.array([0.0, 0.0, 9.81]) + rng.normal(0.0, 0.05, (n, 3))
    gyr = rng.normal(0.0, 0.01, (n, 3))
    mg = np.array([20.0, 5.0, -40.0]) + rng.normal(0.0, 0.5, (n, 3)) if mag else None
    q_ref = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    return ImuLog(t=t, acc=acc, gyr=gyr, mag=mg, q_ref=q_ref, rate=fs)


def test_filter_log_thesis_preset_equals_direct_filter_and_is_json():
    log = make_log()
    run = kf.filter_log(log, preset="thesis")
    assert set(run.params) == {"acc", "gyr", "mag"}
    json.dumps(run.params)  # plain lists and floats
    for sensor in ("acc", "gyr", "mag"):
        raw = log.sensor(sensor)
        tuning = kf.thesis_tuning(raw, log.rate, sensor)
        direct = kf.kalman_filter(raw, log.rate, np.diag(tuning.q), np.diag(tuning.r), p0=tuning.p0)
        assert_array_equal(run.log.sensor(sensor), direct.x)
        p = run.params[sensor]
        assert p["preset"] == "thesis" and p["enabled"] and len(p["q"]) == 3
        assert_allclose(p["r"], np.diag(tuning.r), rtol=0)
        assert_allclose(p["k_ss"], tuning.k_ss, rtol=0)
        assert isinstance(p["cutoff_hz"][0], float) and isinstance(p["lag_samples"][0], float)
    assert run.log.t is log.t and run.log.q_ref is log.q_ref


def test_filter_log_overrides_and_smoothing():
    log = make_log(mag=False)
    run = kf.filter_log(
        log,
        preset="thesis",
        smooth=True,
        overrides={"gyr": {"enabled": False}, "acc": {"r": 0.01, "cutoff_hz": 5.0}},
    )
    assert run.log.gyr is log.gyr
    assert run.params["gyr"]["enabled"] is False and run.params["gyr"]["q"] is None
    assert "mag" not in run.params
    assert_allclose(run.params["acc"]["cutoff_hz"], [5.0] * 3, rtol=1e-12)
    lam = kf.lambda_for_cutoff(5.0, log.rate)
    assert_allclose(run.params["acc"]["q"], [lam * 0.01] * 3, rtol=1e-15)
    assert run.params["acc"]["smoothed"] is True
    expected = kf.rts_smooth(log.acc, log.rate, lam * 0.01, 0.01, p0=1e-6)
    assert_array_equal(run.log.acc, expected.x)
    json.dumps(run.params)


def test_filter_log_none_preset_and_bad_overrides():
    log = make_log()
    run = kf.filter_log(log, preset="none")
    assert run.log.acc is log.acc and all(not p["enabled"] for p in run.params.values())
    run = kf.filter_log(log, preset="none", overrides={"mag": {"r": 0.25, "q": 1e-4}})
    assert_array_equal(run.log.mag, kf.kalman_filter(log.mag, log.rate, 1e-4, 0.25).x)
    with pytest.raises(InputError, match="needs q or cutoff_hz"):
        kf.filter_log(log, preset="none", overrides={"mag": {"r": 0.25}})
    with pytest.raises(InputError, match="unknown sensor"):
        kf.filter_log(log, overrides={"baro": {"r": 1.0}})
    with pytest.raises(InputError, match="unknown keys"):
        kf.filter_log(log, overrides={"acc": {"gain": 1.0}})
    with pytest.raises(InputError, match="not both"):
        kf.filter_log(log, overrides={"acc": {"q": 1.0, "cutoff_hz": 3.0}})
    with pytest.raises(InputError, match="preset"):
        kf.filter_log(log, preset="fancy")


def test_filter_log_progress_spans_sensors_and_cancels():
    log = make_log(n=3000)
    seen: list[float] = []
    kf.filter_log(log, preset="thesis", progress=seen.append)
    assert seen == sorted(seen) and seen[-1] == 1.0 and len(seen) == 3
    with pytest.raises(kf.Cancelled):
        kf.filter_log(log, preset="thesis", progress=lambda f: f < 0.5)


# ------------------------------------------------------------------------ noise model


def _noise_for(samples: np.ndarray, fs: float):
    """fit_noise of the overlapping ADEV when imulab.core.noise exists."""
    from imulab.core.allan import allan_deviation

    return noise_mod.fit_noise(allan_deviation(samples, fs))


def test_noise_model_tuning_recovers_white_noise_variance():
    fs = 200.0
    sigma = np.array([0.02, 0.05, 0.1])
    y = np.random.default_rng(10).normal(size=(200_000, 3)) * sigma
    noise = _noise_for(y, fs)
    tuning = kf.noise_model_tuning(y, fs, noise=noise)
    # R = N^2 fs is the per-sample white variance: sigma^2 (+ quantization, absent here).
    assert_allclose(np.diag(tuning.r), sigma**2, rtol=0.03)
    assert_allclose(tuning.cutoff_hz, kf.default_cutoff_hz(fs), rtol=1e-12)
    assert kf.default_cutoff_hz(fs) == 20.0 and kf.default_cutoff_hz(40.0) == 10.0
    assert_allclose(np.diag(tuning.p0), np.diag(tuning.r), rtol=0)
    t2 = kf.noise_model_tuning(y, fs, lam=0.5, noise=noise)
    assert_allclose(np.diag(t2.q) / np.diag(t2.r), 0.5, rtol=1e-15)


def test_noise_model_preset_in_filter_log():
    log = make_log(n=20_000, mag=False)
    run = kf.filter_log(log, preset="noise-model", cutoff_hz=10.0)
    json.dumps(run.params)
    for sensor in ("acc", "gyr"):
        p = run.params[sensor]
        assert_allclose(p["cutoff_hz"], [10.0] * 3, rtol=1e-12)
        # docs/algorithms.md: R = N^2 fs + 3 Q^2 fs^2 from the fit of this very log.
        noise = _noise_for(log.sensor(sensor), log.rate)
        white = np.asarray(noise.white, dtype=np.float64)
        quant = np.nan_to_num(np.asarray(noise.quantization, dtype=np.float64))
        expected = white**2 * log.rate + 3.0 * quant**2 * log.rate**2
        assert_allclose(p["r"], expected, rtol=1e-12)
        assert_array_equal(
            run.log.sensor(sensor),
            kf.kalman_filter(log.sensor(sensor), log.rate, p["q"], p["r"], p0=p["p0"]).x,
        )


# ---------------------------------------------------------------------------------- CLI


def run_filter_cli(argv: list[str]) -> int:
    """Parse and run ``imulab filter`` alone (the other sub-commands are not needed)."""
    import argparse

    from imulab.cli import filter as filter_cli

    parser = argparse.ArgumentParser(prog="imulab")
    filter_cli.register(parser.add_subparsers())
    args = parser.parse_args(["filter", *argv])
    return args.func(args)


def test_cli_filter_round_trip(tmp_path, capsys):
    from imulab.io.export import write_csv
    from imulab.io.loader import load

    src = tmp_path / "in.csv"
    write_csv(src, make_log(n=3000))
    out = tmp_path / "out.csv.gz"
    assert run_filter_cli([str(src), "-o", str(out), "--smooth", "--sensor", "acc", "--json"]) == 0
    printed = json.loads(capsys.readouterr().out)
    assert printed["output"] == str(out) and printed["smooth"] is True
    assert printed["params"]["gyr"]["enabled"] is False
    raw = load(src)
    expected = kf.filter_log(
        raw,
        preset="thesis",
        smooth=True,
        overrides={"gyr": {"enabled": False}, "mag": {"enabled": False}},
    )
    filtered = load(out)
    assert_array_equal(filtered.acc, expected.log.acc)
    assert_array_equal(filtered.gyr, raw.gyr)
    assert printed["params"]["acc"]["q"] == expected.params["acc"]["q"]
    import gzip

    header = [ln for ln in gzip.open(out, "rt").read().splitlines() if ln.startswith("#")]
    assert header[0].startswith("# imulab filter preset=thesis smooth=true acc q=[")
    assert "cutoff_hz=[" in header[0] and "lag_samples=[" in header[0]


def test_cli_filter_explicit_q_r_and_bad_options(tmp_path, capsys):
    from imulab.io.export import write_csv
    from imulab.io.loader import load

    src = tmp_path / "in.csv"
    write_csv(src, make_log(n=1000))
    out = tmp_path / "out.csv"
    argv = [str(src), "-o", str(out), "--preset", "none", "--q", "1e-4", "--r", "0.01,0.02,0.03"]
    assert run_filter_cli([*argv, "--sensor", "gyr"]) == 0
    assert "gyr q=[0.0001,0.0001,0.0001] r=[0.01,0.02,0.03]" in capsys.readouterr().out
    raw = load(src)
    assert_array_equal(
        load(out).gyr, kf.kalman_filter(raw.gyr, raw.rate, 1e-4, [0.01, 0.02, 0.03]).x
    )
    for bad, message in [
        (["--q", "1,2"], "--q takes 1 or 3"),
        (["--cutoff", "x"], "--cutoff must be a number"),
        (["--cutoff", "5", "--q", "1"], "not both"),
        (["--preset", "magic"], "--preset must be one of"),
        (["--sensor", "baro"], "--sensor must be one of"),
        (["--r", "-1", "--q", "1"], "must be > 0"),
    ]:
        with pytest.raises(InputError, match=message):
            run_filter_cli([str(src), "-o", str(out), *bad])


# ------------------------------------------------------------------- shared data (BROAD)

TRIAL_02 = ("broad", "02_undisturbed_slow_rotation_B.csv.gz")


def broad_total_rmse_deg(q_est: np.ndarray, q_ref: np.ndarray, movement: np.ndarray) -> float:
    """BROAD's metric: q_err = q_est * conj(q_ref), total = 2 acos(|w|), RMSE over movement."""
    w1, x1, y1, z1 = q_est.T
    w2, x2, y2, z2 = (q_ref * np.array([1.0, -1.0, -1.0, -1.0])).T
    w = w1 * w2 - x1 * x2 - y1 * y2 - z1 * z2
    angle = 2.0 * np.degrees(np.arccos(np.clip(np.abs(w), 0.0, 1.0)))
    mask = movement & np.isfinite(angle)
    return float(np.sqrt(np.mean(angle[mask] ** 2)))


@pytest.mark.shared
@needs_shared(*TRIAL_02)
def test_thesis_preset_on_broad_trial_02_matches_algorithms_md():
    from imulab.io.loader import load

    log = load(shared_file(*TRIAL_02))
    run = kf.filter_log(log, preset="thesis")
    # docs/algorithms.md: at about 53,000 samples, K_ss = 0.055, 2.6 Hz at 285 Hz, 17 lag.
    for sensor in ("acc", "gyr", "mag"):
        p = run.params[sensor]
        assert [round(v, 3) for v in p["k_ss"]] == [0.055] * 3
        assert [round(v, 1) for v in p["cutoff_hz"]] == [2.6] * 3
        assert [round(v) for v in p["lag_samples"]] == [17] * 3
    # ... and fed to VQF 9D the filtered signals give 6.15 deg total RMSE (raw 1.38).
    vqf = pytest.importorskip("vqf")
    totals = []
    for source in (log, run.log):
        est = vqf.VQF(1.0 / log.rate).updateBatch(
            np.ascontiguousarray(source.gyr),
            np.ascontiguousarray(source.acc),
            np.ascontiguousarray(source.mag),
        )
        totals.append(broad_total_rmse_deg(est["quat9D"], log.q_ref, log.movement))
    assert [round(t, 2) for t in totals] == [1.38, 6.15]


def test_second_difference_noise_recovers_white_noise_under_motion():
    # Closed form: var(y[i+1] - 2 y[i] + y[i-1]) = 6 sigma^2 for white y; a slow sinusoid of
    # 50x the noise amplitude adds s'' dt^2 terms that are negligible at 200 Hz.
    rng = np.random.default_rng(5)
    fs, sigma, n = 200.0, 0.02, 40_000
    t = np.arange(n) / fs
    motion = np.column_stack([np.sin(2 * np.pi * 0.5 * t), np.cos(2 * np.pi * 0.3 * t), t * 0])
    y = motion + sigma * rng.standard_normal((n, 3))
    assert_allclose(second_difference_noise(y), sigma**2, rtol=0.05)


def test_noise_model_preset_falls_back_to_the_second_difference_on_a_short_log():
    # 30 samples at 100 Hz: no tau of the Allan deviation can show the white-noise slope, so R
    # comes from the second-difference noise floor instead of an error.
    log = make_log(n=30, mag=False)
    run = kf.filter_log(log, preset="noise-model")
    assert log.acc is not None
    assert_allclose(run.params["acc"]["r"], second_difference_noise(log.acc), rtol=1e-12)
    # Giving r explicitly still wins.
    run = kf.filter_log(
        log, preset="noise-model", overrides={"acc": {"r": 0.05**2}, "gyr": {"r": 0.01**2}}
    )
    assert run.params["acc"]["r"] == [0.05**2] * 3
    assert_allclose(run.params["acc"]["cutoff_hz"], [20.0] * 3, rtol=1e-12)


def test_noise_model_tuning_refuses_a_constant_signal():
    from imulab.core.allan import allan_deviation

    y = np.random.default_rng(11).normal(size=(5000, 3))
    fit = noise_mod.fit_noise(allan_deviation(y, 100.0))
    unfit = dataclasses.replace(fit, white=(None, None, None))
    with pytest.raises(InputError, match="white noise not identifiable"):
        kf.noise_model_tuning(np.ones((5000, 3)), 100.0, noise=unfit)


def test_cli_main_exit_codes(tmp_path, capsys):
    from imulab.cli import main
    from imulab.io.export import write_csv

    src = tmp_path / "in.csv"
    write_csv(src, make_log(n=500))
    assert main(["filter", str(src), "-o", str(tmp_path / "o.csv"), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n"] == 500
    assert main(["filter", str(src), "-o", str(tmp_path / "o.csv"), "--r", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("imulab filter: error:") and "> 0" in err[0]
