"""tune_filter_for_attitude: the search against a reference, its invariants and its reproducibility.

Oracles: invariants of the search (coordinate descent from "no filter", so never worse than no
filter on the tuning half; the chosen point is the lowest of the grid within MIN_GAIN), and an
independent recomputation of every reported RMSE through filter_log + estimate_attitude +
attitude_errors. On BROAD (skipped without IMULAB_SHARED_DATA): docs/algorithms.md (the thesis
preset makes a good estimator several times worse).
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
from shareddata import needs_shared, shared_file

from imulab.core.attitude import estimate_attitude
from imulab.core.kalman import Cancelled, filter_log
from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.eval.metrics import attitude_errors
from imulab.eval.tuning import (
    MIN_GAIN,
    MIN_SCORED_PER_HALF,
    best_for_attitude_overrides,
    default_cutoffs,
    tune_filter_for_attitude,
)
from imulab.sim import simulate

TRIAL = ("broad", "02_undisturbed_slow_rotation_B.csv.gz")

EST = "thesis-ekf"  # C, deterministic, and its tuning is fixed (Watson's)


@pytest.fixture(scope="module")
def sim_log() -> ImuLog:
    """60 s of fast rotation at 100 Hz with the true orientation as reference and movement."""
    log = simulate(duration=60.0, rate=100.0, profile="fast-rotation", sensor="mpu6050", seed=0).log
    assert log.q_ref is not None and log.movement is not None
    return log


@pytest.fixture(scope="module")
def shaken_log() -> ImuLog:
    """Slow rotation of an ideal sensor whose accelerometer also feels a 37 Hz vibration of
    6 m/s^2: a low-pass on the accelerometer well below 37 Hz must help an EKF that takes the
    accelerometer as a white-noise measurement of gravity."""
    log = simulate(duration=60.0, rate=100.0, profile="slow-rotation", sensor="ideal", seed=0).log
    assert log.acc is not None
    vibration = 6.0 * np.sin(2.0 * np.pi * 37.0 * log.t)[:, None] * np.array([1.0, 0.6, 0.8])
    return dataclasses.replace(log, acc=log.acc + vibration)


@pytest.fixture(scope="module")
def tuned(sim_log):
    return tune_filter_for_attitude(sim_log, EST)


@pytest.fixture(scope="module")
def tuned_shaken(shaken_log):
    return tune_filter_for_attitude(shaken_log, EST)


def _halves(log: ImuLog, split: int) -> tuple[slice, slice]:
    return slice(0, split), slice(split, None)


def _recompute(log: ImuLog, overrides, part: slice):
    src = filter_log(log, preset="noise-model", overrides=overrides).log
    q = estimate_attitude(src, EST).q
    mv = None if log.movement is None else log.movement[part]
    return attitude_errors(q[part], log.q_ref[part], mv)


# --- invariants of the search ---------------------------------------------------------------------


@pytest.mark.parametrize("which", ["tuned", "tuned_shaken"])
def test_never_worse_than_no_filter_on_the_tuning_half(which, request):
    r = request.getfixturevalue(which)
    assert r.best.tune.total_deg <= r.no_filter.tune.total_deg
    # the chosen point is the lowest of every trial, up to the MIN_GAIN a change must bring
    lowest = min(g.rmse.total_deg for g in r.grid)
    assert lowest <= r.best.tune.total_deg <= lowest / (1.0 - MIN_GAIN) + 1e-12


def test_grid_contains_no_filter_and_every_cutoff(tuned, sim_log):
    assert tuned.sensors == ("acc", "gyr", "mag")
    assert tuned.cutoffs_hz == default_cutoffs(sim_log.rate)
    for sensor in tuned.sensors:
        line = [g for g in tuned.grid if g.pass_index == 0 and g.sensor == sensor]
        assert [g.cutoff_hz for g in line][0] is None  # "no filter" is tried first
        assert sorted(g.cutoff_hz for g in line if g.cutoff_hz is not None) == list(
            tuned.cutoffs_hz
        )
    # the first trial is no filter anywhere, and it is the reported no-filter score
    first = tuned.grid[0]
    assert all(c is None for c in first.setting.values())
    assert first.rmse.total_deg == tuned.no_filter.tune.total_deg


def test_default_grid_spans_half_a_hertz_to_near_nyquist():
    g = default_cutoffs(285.714)
    assert g[0] == 0.5 and g[-1] == pytest.approx(0.9 * 285.714 / 2, rel=1e-12)
    steps = np.diff(np.log10(g))
    # evenly log-spaced (up to the 3-digit rounding), at least 5 a decade
    np.testing.assert_allclose(steps, steps.mean(), atol=0.003)
    assert 0.15 < steps.mean() <= 0.2
    assert all(np.diff(g) > 0)


def test_halves_hold_equal_numbers_of_scored_samples(tuned, sim_log):
    scored = sim_log.movement & np.isfinite(sim_log.q_ref).all(axis=1)
    a, b = _halves(sim_log, tuned.split_index)
    assert abs(int(scored[a].sum()) - int(scored[b].sum())) <= 1
    assert tuned.best.tune.n_used == int(scored[a].sum())
    assert tuned.best.held_out.n_used == int(scored[b].sum())
    assert tuned.split_time_s == sim_log.t[tuned.split_index]


# --- the search finds a real gain when there is one -----------------------------------------------


def test_vibration_is_filtered_out_and_the_gain_holds_out(tuned_shaken):
    r = tuned_shaken
    acc = r.setting["acc"]
    assert acc is not None and acc < 37.0 / 2  # well below the vibration
    # measured: 23.8 -> 0.72 deg (tuning half), 21.6 -> 0.85 deg (held out); the vibration-free
    # log gives 0.21 deg
    assert r.best.tune.total_deg < 0.1 * r.no_filter.tune.total_deg
    assert r.best.held_out.total_deg < 0.1 * r.no_filter.held_out.total_deg
    assert "held-out second half it is lower too" in r.verdict
    assert f"{r.no_filter.tune.total_deg:.3f} to {r.best.tune.total_deg:.3f} deg" in r.verdict


def test_no_filter_verdict_when_every_cutoff_hurts(sim_log):
    # a 0.5 Hz low-pass lags the gravity direction by seconds during fast rotation
    r = tune_filter_for_attitude(sim_log, EST, sensors=("acc", "gyr"), cutoffs_hz=(0.5,))
    assert r.setting == {"acc": None, "gyr": None, "mag": None}
    assert r.overrides == {s: {"enabled": False} for s in ("acc", "gyr", "mag")}
    assert r.best == r.no_filter
    assert r.verdict.startswith("The best filter for thesis-ekf's total attitude error here is no")
    assert "0.5 Hz on the accelerometer, 0.5 Hz on the gyroscope" in r.verdict
    assert "held-out" in r.verdict
    src = filter_log(sim_log, preset="noise-model", overrides=r.overrides).log
    for sensor in sim_log.sensors():
        np.testing.assert_array_equal(src.sensor(sensor), sim_log.sensor(sensor))


# --- the result reproduces ------------------------------------------------------------------------


@pytest.mark.parametrize("which", ["tuned", "tuned_shaken"])
def test_overrides_reproduce_the_reported_rmse(which, request):
    r = request.getfixturevalue(which)
    log = request.getfixturevalue("sim_log" if which == "tuned" else "shaken_log")
    overrides = json.loads(json.dumps(r.overrides))  # JSON-serializable, and used as JSON
    assert set(overrides) == set(log.sensors())
    a, b = _halves(log, r.split_index)
    for part, score in ((a, r.best.tune), (b, r.best.held_out), (slice(None), r.best.full)):
        e = _recompute(log, overrides, part)
        assert e.total_rmse_deg == pytest.approx(score.total_deg, rel=1e-12)
        assert e.heading_rmse_deg == pytest.approx(score.heading_deg, rel=1e-12)
        assert e.inclination_rmse_deg == pytest.approx(score.inclination_deg, rel=1e-12)
    # no filter is the raw log
    raw = estimate_attitude(log, EST).q
    e = attitude_errors(raw[a], log.q_ref[a], log.movement[a])
    assert e.total_rmse_deg == pytest.approx(r.no_filter.tune.total_deg, rel=1e-12)


def test_r_in_the_overrides_does_not_change_the_filtered_signal(tuned, sim_log):
    """With P0 = R and Q = lambda(cutoff) R the gain sequence does not depend on R (closed form:
    every covariance scales with R), so the overrides' r is bookkeeping, not a tuning knob."""
    scaled = {
        s: ({**o, "r": [1e3 * v for v in o["r"]]} if "r" in o else o)
        for s, o in tuned.overrides.items()
    }
    a = filter_log(sim_log, preset="noise-model", overrides=tuned.overrides).log
    b = filter_log(sim_log, preset="noise-model", overrides=scaled).log
    for sensor in sim_log.sensors():
        np.testing.assert_allclose(a.sensor(sensor), b.sensor(sensor), rtol=1e-12, atol=0)
    # disabled sensors come back untouched
    for sensor, o in tuned.overrides.items():
        if o == {"enabled": False}:
            np.testing.assert_array_equal(a.sensor(sensor), sim_log.sensor(sensor))


def test_thesis_score_is_evaluate_logs_filtered_row(tuned, sim_log):
    from imulab.eval.evaluate import evaluate_log

    ev = evaluate_log(sim_log, estimators=(EST,), inputs=("raw", "filtered"))
    rows = {r["input"]: r for r in ev.rows}
    assert tuned.thesis is not None
    assert tuned.thesis.full.total_deg == pytest.approx(
        rows["filtered"]["total_rmse_deg"], rel=1e-12
    )
    assert tuned.no_filter.full.total_deg == pytest.approx(rows["raw"]["total_rmse_deg"], rel=1e-12)


def test_result_is_json_and_says_held_out(tuned):
    out = json.loads(json.dumps(tuned.to_json()))
    assert out["estimator"] == EST and out["metric"] == "total"
    assert {"best", "no_filter", "thesis", "grid", "overrides", "verdict"} <= set(out)
    assert len(out["grid"]) == len(tuned.grid)
    assert "held-out" in tuned.verdict and "tuning half" in tuned.verdict


def test_best_for_attitude_overrides_is_the_tuned_setting(tuned, sim_log):
    assert best_for_attitude_overrides(sim_log, EST) == tuned.overrides


def test_metric_and_sensor_subset(sim_log):
    r = tune_filter_for_attitude(
        sim_log, EST, sensors=("acc",), cutoffs_hz=(2.0, 20.0), metric="inclination"
    )
    assert r.sensors == ("acc",) and r.cutoffs_hz == (2.0, 20.0)
    assert r.overrides["gyr"] == {"enabled": False} and r.overrides["mag"] == {"enabled": False}
    assert {g.sensor for g in r.grid} == {"acc"}
    assert r.best.tune.inclination_deg <= r.no_filter.tune.inclination_deg
    assert "inclination" in r.verdict


def test_progress_reports_and_cancels(sim_log):
    seen: list[float] = []
    tune_filter_for_attitude(
        sim_log, EST, sensors=("acc",), cutoffs_hz=(5.0,), progress=seen.append
    )
    assert seen[-1] == 1.0 and all(0.0 < f <= 1.0 for f in seen)
    assert seen == sorted(seen)
    with pytest.raises(Cancelled):
        tune_filter_for_attitude(sim_log, EST, progress=lambda f: False)


# --- bad input ------------------------------------------------------------------------------------


def test_no_reference_raises(sim_log):
    log = dataclasses.replace(sim_log, q_ref=None)
    with pytest.raises(InputError, match="no reference orientation .* tuning the filter"):
        tune_filter_for_attitude(log, EST)


def test_too_few_valid_reference_samples_raise(sim_log):
    q = np.full_like(sim_log.q_ref, np.nan)
    keep = np.nonzero(sim_log.movement)[0][: 2 * MIN_SCORED_PER_HALF - 1]
    q[keep] = sim_log.q_ref[keep]
    with pytest.raises(InputError, match=r"only 199 samples with a valid reference and movement"):
        tune_filter_for_attitude(dataclasses.replace(sim_log, q_ref=q), EST)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"estimator": "nope"}, "unknown estimator"),
        ({"metric": "yaw"}, "unknown metric"),
        ({"sensors": ("baro",)}, "unknown sensor 'baro'"),
        ({"cutoffs_hz": (60.0,)}, r"\(0, 50\] Hz"),
        ({"cutoffs_hz": ()}, "at least one cutoff"),
    ],
)
def test_bad_arguments_raise(sim_log, kwargs, message):
    with pytest.raises(InputError, match=message):
        tune_filter_for_attitude(sim_log, **{"estimator": EST, **kwargs})


def test_sensors_absent_from_the_log_raise(sim_log):
    log = dataclasses.replace(sim_log, mag=None)
    with pytest.raises(InputError, match="none of .* is in this log"):
        tune_filter_for_attitude(log, EST, sensors=("mag",))


# --- BROAD ----------------------------------------------------------------------------------------


@pytest.mark.shared
@needs_shared(*TRIAL)
def test_broad_trial_02_imulab():
    """BROAD (Laidig et al., Data 6(7):72, 2021, CC BY 4.0), trial 02, estimator imulab.

    Measured (default grid): no filter 0.839 / 1.309 deg total (tuning / held-out half), the
    thesis preset 4.70 / 7.26 deg; the search keeps a 0.5 Hz magnetometer filter for a 4.8 %
    gain on the tuning half that does not hold out (3.07 deg).
    """
    from imulab.io.loader import load

    log = load(shared_file(*TRIAL))
    r = tune_filter_for_attitude(log, "imulab")
    assert r.best.tune.total_deg <= r.no_filter.tune.total_deg
    assert r.no_filter.full.total_deg < 2.0  # 1.10 measured (VQF: 1.38, data README)
    assert r.thesis is not None
    # docs/algorithms.md: the thesis preset makes a good estimator several times worse
    assert r.thesis.tune.total_deg > 3.0 * r.no_filter.tune.total_deg
    assert r.thesis.held_out.total_deg > 3.0 * r.no_filter.held_out.total_deg
    assert r.thesis.full.total_deg > 2.0 * r.best.full.total_deg  # 6.12 vs 2.24 measured
    assert "held-out" in r.verdict


# --- the command ----------------------------------------------------------------------------------


def test_evaluate_tune_command(tmp_path, sim_log, tuned, capsys):
    from imulab.cli import main
    from imulab.io.export import write_csv

    path = tmp_path / "sim.csv"
    write_csv(str(path), sim_log)
    argv = ["evaluate", str(path), "--estimators", EST, "--inputs", "raw", "--tune"]
    assert main([*argv, "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"results", "statistics", "tuning", "warnings"}  # + the loader warnings
    got = out["tuning"][EST]
    # the CSV round trip is exact, so the command finds the same setting as the API
    assert got["overrides"] == json.loads(json.dumps(tuned.overrides))
    assert got["best"]["tune"]["total_rmse_deg"] == pytest.approx(tuned.best.tune.total_deg)
    assert got["verdict"] == tuned.verdict
    assert main([*argv, "--tune-sensors", "acc", "--tune-metric", "inclination"]) == 0
    text = capsys.readouterr().out
    assert "filter tuning for thesis-ekf: inclination RMSE" in text and "(* = chosen)" in text
    assert "held-out" in text and "thesis preset" in text


def test_a_log_that_never_moves_is_tuned_on_all_its_samples() -> None:
    """A static recording with a reference marks no sample as movement: the search scores every
    valid sample, as the RMSE table does, instead of refusing for want of moving samples (the
    dashboard's default preset on such a log)."""
    log = simulate(duration=20.0, rate=50.0, profile="static", sensor="mpu6050", seed=4).log
    log = dataclasses.replace(log, movement=np.zeros(log.n, dtype=bool))
    result = tune_filter_for_attitude(log, estimator="imulab")
    assert result.to_json()["verdict"]
