"""Overlapping Allan deviation: published vectors that need no shared data (NIST SP 1065 NBS14),
closed forms, the numpy twin, the strict binding and the facade's input checks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from oracles import overlapping_avar_reference
from scipy.stats import chi2

from imulab import _core
from imulab.core.allan import AllanResult, allan_deviation, tau_grid
from imulab.core.allan_ci import edf_greenhall, noise_id_lag1
from imulab.errors import InputError

# NIST SP 1065 (Riley 2008), section 12.3, Table 31: the 9-point NBS14 frequency set.
NBS14_9 = np.array([892, 809, 823, 798, 671, 644, 883, 903, 677], dtype=np.float64)


def nbs14_1000() -> np.ndarray:
    """The NBS14 1000-point set from its published recurrence (SP 1065 section 12.3):
    n0 = 1234567890, n[i+1] = 16807 n[i] mod 2147483647, y = n / 2147483647."""
    out = np.empty(1000)
    v = 1234567890
    for i in range(1000):
        out[i] = v / 2147483647.0
        v = (16807 * v) % 2147483647
    return out


def c_avar(y: np.ndarray, m: np.ndarray, blocked: bool) -> tuple[np.ndarray, np.ndarray]:
    out = np.empty((m.size,) if y.ndim == 1 else (m.size, y.shape[1]))
    terms = np.empty(m.size)
    _core.allan_overlapping(y, m.astype(np.float64), out, terms, blocked=blocked)
    return out, terms


# --- published values -------------------------------------------------------------------------


def test_nbs14_9_point_oadev() -> None:
    # SP 1065 Table 31: OADEV(tau = 1, 2) = 91.22945, 85.95287 (ADEV, non-overlapping, is not
    # provided by imulab, so only the overlapping values are checked).
    r = allan_deviation(NBS14_9, 1.0, taus=[1.0, 2.0])
    np.testing.assert_allclose(r.adev, [91.22945, 85.95287], rtol=1e-6)
    np.testing.assert_array_equal(r.n_terms, [8, 6])


def test_nbs14_1000_point_oadev() -> None:
    # SP 1065 Table 32: OADEV(tau = 1, 10, 100) = 2.922319e-01, 9.159953e-02, 3.241343e-02.
    r = allan_deviation(nbs14_1000(), 1.0, taus=[1.0, 10.0, 100.0])
    np.testing.assert_allclose(r.adev, [2.922319e-01, 9.159953e-02, 3.241343e-02], rtol=1e-6)
    np.testing.assert_array_equal(r.n_terms, [999, 981, 801])


# --- closed forms and invariants -------------------------------------------------------------


def test_white_noise_adev_is_sigma_over_sqrt_m_within_bounds() -> None:
    # White rate noise: ADEV(tau) = sigma / sqrt(tau / tau0) (IEEE Std 952 annex C). Every
    # estimate is within 3 half-widths of its interval, and the 68.3 % intervals cover the truth
    # 68.3 % of the time over 100 independent logs (binomial sd 0.047 per m; 0.55..0.81).
    rng = np.random.default_rng(7)
    sigma, fs = 0.02, 50.0
    y = sigma * rng.standard_normal(400_000)
    r = allan_deviation(y, fs)
    truth = sigma / np.sqrt(r.m)
    half = np.where(truth > r.adev, r.hi - r.adev, r.adev - r.lo)
    assert np.all(np.abs(r.adev - truth) <= 3.0 * half)
    assert np.all(r.alpha[r.m <= 1024] == 0)  # white FM identified while >= 30 points remain
    taus = np.array([1.0, 4.0, 16.0, 64.0]) / fs
    covered = np.zeros(4)
    for _ in range(100):
        rr = allan_deviation(sigma * rng.standard_normal(2048), fs, taus=taus)
        t = sigma / np.sqrt(rr.m)
        covered += (rr.lo <= t) & (t <= rr.hi)
    assert np.all((covered / 100 >= 0.55) & (covered / 100 <= 0.81)), covered


def test_linear_drift_closed_form() -> None:
    # y = a t + b: cluster means step by a tau, AVAR = a^2 tau^2 / 2 exactly.
    fs, a = 10.0, 0.3
    t = np.arange(1001) / fs
    r = allan_deviation(a * t + 5.0, fs, taus="decade")
    np.testing.assert_allclose(r.adev, a * r.tau / np.sqrt(2.0), rtol=1e-11)


def test_c_matches_numpy_twin_1e6_with_offset() -> None:
    # 1e6 samples at an accelerometer's 9.81 offset plus a rate random walk: the C phase form
    # (compensated float64) against the long-double textbook twin.
    rng = np.random.default_rng(3)
    n = 1_000_000
    y = 9.81 + 0.05 * rng.standard_normal(n) + np.cumsum(1e-4 * rng.standard_normal(n))
    m = tau_grid(n, 1.0, "octave")
    ref, ref_terms = overlapping_avar_reference(y, m)
    for blocked in (False, True):
        avar, terms = c_avar(y, m, blocked)
        np.testing.assert_allclose(avar, ref, rtol=1e-12, atol=0)
        np.testing.assert_array_equal(terms, ref_terms)


def test_c_matches_numpy_twin_2d() -> None:
    rng = np.random.default_rng(13)
    n = 100_000
    y = 0.05 * rng.standard_normal((n, 3)) + np.array([0.01, -9.81, 250.0])
    m = tau_grid(n, 1.0, "decade")
    avar, terms = c_avar(y, m, True)
    ref, ref_terms = overlapping_avar_reference(y, m)
    np.testing.assert_allclose(avar, ref, rtol=1e-12, atol=0)
    np.testing.assert_array_equal(terms, ref_terms)


def test_blocked_and_per_tau_variants_identical() -> None:
    rng = np.random.default_rng(11)
    y = rng.standard_normal((50_001, 2)) + 3.0
    m = tau_grid(50_001, 1.0, "dense")
    a0, t0 = c_avar(y, m, blocked=False)
    a1, t1 = c_avar(y, m, blocked=True)
    np.testing.assert_array_equal(a0, a1)
    np.testing.assert_array_equal(t0, t1)


def test_strided_column_equals_contiguous_copy() -> None:
    rng = np.random.default_rng(5)
    y = rng.standard_normal((10_000, 4))
    m = np.array([1, 3, 64, 4999])
    both, _ = c_avar(y, m, True)
    for j in range(4):
        single, _ = c_avar(np.ascontiguousarray(y[:, j]), m, True)
        np.testing.assert_array_equal(both[:, j], single)


@pytest.mark.parametrize("n", [3, 4, 63, 64, 65, 1023, 1024, 1025, 1279, 2305, 17_000])
def test_phase_of_a_strided_column_equals_its_contiguous_copy(n: int) -> None:
    # a column of (n, 3) takes the scalar block sums, its contiguous copy the AVX2 lanes
    # (sixteen blocks at a time, then four, then one): the same bits at every tail length
    y = np.random.default_rng(n).standard_normal((n, 3)) * 40.0 + 3.0
    strided, contiguous = np.empty((1, n + 1)), np.empty((1, n + 1))
    _core.allan_phase(y, strided, column=1)
    _core.allan_phase(np.ascontiguousarray(y[:, 1]), contiguous)
    np.testing.assert_array_equal(strided, contiguous)


def test_phase_input_equals_rate_input() -> None:
    rng = np.random.default_rng(2)
    y = rng.standard_normal(5000)
    x = np.concatenate(([0.0], np.cumsum(y))) / 4.0  # phase at fs = 4 Hz
    a = allan_deviation(y, 4.0)
    b = allan_deviation(x, 4.0, data_type="phase")
    np.testing.assert_allclose(b.adev, a.adev, rtol=1e-10)
    np.testing.assert_array_equal(b.n_terms, a.n_terms)


# --- tau grids, noise id, edf ----------------------------------------------------------------


def test_tau_grids() -> None:
    n = 100_001  # max m = 50000
    np.testing.assert_array_equal(tau_grid(n, 1.0, "octave"), 2 ** np.arange(16))
    dec = tau_grid(n, 1.0, "decade")
    np.testing.assert_array_equal(dec[:7], [1, 2, 5, 10, 20, 50, 100])
    assert dec[-1] == 50000
    dense = tau_grid(n, 1.0, "dense")
    assert np.all(np.diff(dense) > 0) and dense[0] == 1 and dense[-1] <= 50000
    per_decade = np.sum((dense >= 1000) & (dense < 10000))
    assert 28 <= per_decade <= 31
    np.testing.assert_array_equal(tau_grid(n, 100.0, np.array([0.01, 0.5, 0.5, 2.0])), [1, 50, 200])


def test_named_grids_are_cached_but_each_call_owns_its_array() -> None:
    first = tau_grid(100_001, 1.0, "dense")
    first[:] = 7  # the caller's copy, not the cache
    again = tau_grid(100_001, 1.0, "dense")
    assert again[0] == 1 and np.all(np.diff(again) > 0)
    np.testing.assert_array_equal(tau_grid(11, 1.0, "all"), [1, 2, 3, 4, 5])
    with pytest.raises(InputError, match="'octave', 'decade', 'dense', 'all'"):
        tau_grid(1001, 1.0, "hourly")


def test_edf_greenhall_white_fm_stable32_figures() -> None:
    # docs/algorithms.md / Stable32 on PHASE.DAT (1001 phase points, alpha 0, OADEV).
    assert edf_greenhall(0, 1, 1001) == pytest.approx(782.03, abs=0.01)
    assert edf_greenhall(0, 8, 1001) == pytest.approx(165.99, abs=0.01)
    assert edf_greenhall(0, 128, 1001) == pytest.approx(9.551, abs=0.001)


def test_bounds_follow_the_chi2_formula() -> None:
    rng = np.random.default_rng(9)
    r = allan_deviation(rng.standard_normal(3000), 1.0)
    var = r.adev**2
    np.testing.assert_allclose(r.lo**2, r.edf * var / chi2.ppf(0.8415, r.edf), rtol=1e-12)
    np.testing.assert_allclose(r.hi**2, r.edf * var / chi2.ppf(0.1585, r.edf), rtol=1e-12)
    assert np.all(r.lo < r.adev) and np.all(r.adev < r.hi)


@pytest.mark.parametrize(("alpha", "make"), [(0, "white"), (-2, "walk")])
def test_noise_id_on_synthetic_power_laws(alpha: int, make: str) -> None:
    rng = np.random.default_rng(4)
    w = rng.standard_normal(20_000)
    y = w if make == "white" else np.cumsum(w)
    phase = np.concatenate(([0.0], np.cumsum(y)))
    assert noise_id_lag1(phase, 1) == alpha
    assert noise_id_lag1(phase, 16) == alpha
    assert noise_id_lag1(phase, 2000) is None  # 11 points < 30


def test_result_shapes_1d_and_2d() -> None:
    rng = np.random.default_rng(0)
    r1 = allan_deviation(rng.standard_normal(1000), 10.0)
    r2 = allan_deviation(rng.standard_normal((1000, 3)), 10.0)
    assert isinstance(r1, AllanResult)
    assert r1.adev.shape == r1.lo.shape == r1.edf.shape == r1.alpha.shape == (r1.tau.size,)
    assert r2.adev.shape == r2.hi.shape == r2.edf.shape == (r2.tau.size, 3)
    assert r2.n_terms.shape == (r2.tau.size,)
    np.testing.assert_allclose(r1.tau, r1.m / 10.0)
    assert np.all(np.isfinite(r2.lo)) and np.all(np.isfinite(r2.hi))


# --- input validation ------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("samples", "fs", "taus", "message"),
    [
        (np.zeros(2), 1.0, "octave", "too few samples"),
        (np.array([1.0, np.nan, 2.0, 3.0]), 1.0, "octave", "NaN or infinite value at row 1"),
        (np.ones((10, 2)) * np.array([1.0, np.inf]), 1.0, "octave", "column 1"),
        (np.zeros(100), 0.0, "octave", "fs"),
        (np.zeros(100), -5.0, "octave", "fs"),
        (np.zeros(100), float("nan"), "octave", "fs"),
        (np.zeros((10, 2, 2)), 1.0, "octave", "shape"),
        (np.array(["a", "b", "c"]), 1.0, "octave", "dtype"),
        (np.zeros(100), 1.0, "weekly", "taus"),
        (np.zeros(100), 1.0, [60.0], "longest tau"),
        (np.zeros(100), 1.0, [-1.0], "positive"),
    ],
)
def test_bad_inputs_raise_input_error(
    samples: object, fs: float, taus: object, message: str
) -> None:
    with pytest.raises(InputError, match=message):
        allan_deviation(samples, fs, taus=taus)  # type: ignore[arg-type]


# --- the binding -----------------------------------------------------------------------------


def test_binding_rejects_float32_noncontiguous_and_bad_shapes() -> None:
    y = np.zeros(100)
    out = np.empty(2)
    m = np.array([1.0, 2.0])
    with pytest.raises(TypeError, match="y: expected dtype float64"):
        _core.allan_overlapping(y.astype(np.float32), m, out)
    with pytest.raises(TypeError, match="y: expected a C-contiguous"):
        _core.allan_overlapping(np.zeros((100, 2))[:, 0], m, out)
    with pytest.raises(ValueError, match="y: expected 1 to 2 dimensions"):
        _core.allan_overlapping(np.zeros((10, 2, 2)), m, out)
    with pytest.raises(TypeError, match="m: expected dtype float64"):
        _core.allan_overlapping(y, np.array([1, 2]), out)  # int64 exports 'l'
    with pytest.raises(ValueError, match=r"m\[1\]: expected an integer"):
        _core.allan_overlapping(y, np.array([1.0, 2.5]), out)
    with pytest.raises(ValueError, match=r"m\[0\]: 50 exceeds"):
        _core.allan_overlapping(y, [50], np.empty(1))
    with pytest.raises(ValueError, match="out_avar: expected shape"):
        _core.allan_overlapping(y, m, np.empty(3))
    with pytest.raises(ValueError, match="out_avar: expected shape"):
        _core.allan_overlapping(np.zeros((100, 3)), m, np.empty(2))
    with pytest.raises(TypeError, match="out_avar: expected a C-contiguous writable"):
        ro = np.empty(2)
        ro.flags.writeable = False
        _core.allan_overlapping(y, m, ro)
    with pytest.raises(ValueError, match="out_terms: expected shape"):
        _core.allan_overlapping(y, m, out, np.empty(5))
    with pytest.raises(ValueError, match="y: contains NaN"):
        bad = np.zeros(100)
        bad[3] = np.nan
        _core.allan_overlapping(bad, m, out)
    _core.allan_overlapping(y, [1, 2], out)  # a list of ints is accepted


# --- the CLI ---------------------------------------------------------------------------------


def write_static_csv(path: object, n: int, fs: float, seed: int) -> tuple[float, float]:
    """A static log: white noise (acc sigma 0.02 m/s^2, gyr 0.001 rad/s per sample) plus a rate
    random walk (acc K 1e-3, gyr K 1e-4). Returns the densities N_acc, N_gyr."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    acc = 0.02 * rng.standard_normal((n, 3)) + np.array([0.0, 0.0, 9.81])
    acc += np.cumsum(1e-3 / np.sqrt(fs) * rng.standard_normal((n, 3)), axis=0)
    gyr = 0.001 * rng.standard_normal((n, 3))
    gyr += np.cumsum(1e-4 / np.sqrt(fs) * rng.standard_normal((n, 3)), axis=0)
    header = "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z"
    np.savetxt(str(path), np.column_stack([t, acc, gyr]), delimiter=",", header=header,
               comments="", fmt="%.10g")  # fmt: skip
    return 0.02 / np.sqrt(fs), 0.001 / np.sqrt(fs)


def test_cli_json_and_kalibr(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    import json

    import yaml

    from imulab.cli import main

    path = tmp_path / "static.csv"
    n_acc, n_gyr = write_static_csv(path, 100_000, 100.0, seed=3)
    out_yaml = tmp_path / "imu.yaml"
    code = main(["allan", str(path), "--json", "--kalibr", str(out_yaml)])
    captured = capsys.readouterr()
    assert code == 0 and captured.err == ""
    doc = json.loads(captured.out)
    assert doc["rate"] == pytest.approx(100.0)
    gyr = doc["sensors"]["gyr"]
    assert len(gyr["adev"]) == 3 and len(gyr["adev"][0]) == len(gyr["tau"]) == len(gyr["lo"][2])
    np.testing.assert_allclose(gyr["noise"]["white"], n_gyr, rtol=0.02)
    np.testing.assert_allclose(doc["sensors"]["acc"]["noise"]["white"], n_acc, rtol=0.02)
    assert gyr["noise"]["arw_deg_sqrt_h"][0] == pytest.approx(
        gyr["noise"]["white"][0] * 180 / np.pi * 60, rel=1e-12
    )
    kal = yaml.safe_load(out_yaml.read_text())
    assert kal["gyroscope_noise_density"] == pytest.approx(max(gyr["noise"]["white"]), rel=1e-6)
    assert kal["update_rate"] == pytest.approx(100.0)


def test_cli_text_tables(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from imulab.cli import main

    path = tmp_path / "static.csv"
    write_static_csv(path, 20_000, 100.0, seed=4)
    assert main(["allan", str(path), "--taus", "0.1,1,10"]) == 0
    text = capsys.readouterr().out
    assert "== gyr [rad/s] overlapping Allan deviation" in text
    assert "deg/sqrt(h)" in text and "deg/h" in text and "m/s^3/sqrt(Hz)" in text
    assert "quantization x: not identifiable from this log: needs tau <=" in text


@pytest.mark.parametrize(
    ("rows", "args", "message"),
    [
        (5, [], "at least"),
        (200, ["--taus", "soon"], "--taus"),
        (200, ["--taus", "1000"], "longest tau"),
    ],
)
def test_cli_bad_input_exits_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], rows: int, args: list[str], message: str
) -> None:
    from imulab.cli import main

    path = tmp_path / "log.csv"
    write_static_csv(path, rows, 100.0, seed=5)
    assert main(["allan", str(path), *args]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err


def test_samples_beyond_the_c_bound_are_refused_with_the_row():
    # Regression of a libFuzzer finding: finite values near 1e298 overflowed the squared second
    # differences (NaN with status OK); the C core now refuses |y| > IMU_ALLAN_MAX_ABS.
    from imulab.core.allan import MAX_ABS_SAMPLE, allan_deviation

    y = np.random.default_rng(0).normal(size=(1000, 3))
    y[3, 1] = -7.6e298
    with pytest.raises(InputError, match=r"row 3, column 1"):
        allan_deviation(y, 100.0)
    y[3, 1] = MAX_ABS_SAMPLE
    assert np.isfinite(allan_deviation(y, 100.0).adev).all()
