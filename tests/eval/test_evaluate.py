"""evaluate_log and the attitude / evaluate commands on generated logs with a reference."""

from __future__ import annotations

import argparse
import io
import json
import math

import numpy as np
import pytest

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.eval.evaluate import RMSE_FIELDS, evaluate_log
from imulab.io.export import write_csv
from imulab.sim import simulate


@pytest.fixture(scope="module")
def sim_log() -> ImuLog:
    """60 s of slow rotation at 100 Hz from the simulator, truth as the reference."""
    log = simulate(duration=60.0, rate=100.0, profile="slow-rotation", sensor="mpu6050", seed=3).log
    assert log.q_ref is not None
    q = log.q_ref.copy()
    q[100:120] = np.nan  # the reference lost the body for a moment
    q[200] = 0.0
    return ImuLog(t=log.t, acc=log.acc, gyr=log.gyr, mag=log.mag, q_ref=q, rate=log.rate)


def test_rows_cover_every_estimator_and_input(sim_log):
    ev = evaluate_log(sim_log, estimators=("thesis-ekf", "imulab"), inputs=("raw", "filtered"))
    assert [(r["estimator"], r["input"]) for r in ev.rows] == [
        ("thesis-ekf", "raw"),
        ("thesis-ekf", "filtered"),
        ("imulab", "raw"),
        ("imulab", "filtered"),
    ]
    for r in ev.rows:
        for f in RMSE_FIELDS:
            assert isinstance(r[f], float) and r[f] >= 0
        assert r["n_used"] == sim_log.n - 21 and r["mag"] is True
    # the rows are attitude_errors of the results against the reference
    from imulab.eval.metrics import attitude_errors

    res = ev.results[("thesis-ekf", "raw")]
    direct = attitude_errors(res.q, sim_log.q_ref)
    assert ev.rows[0]["total_rmse_deg"] == pytest.approx(direct.total_rmse_deg, rel=1e-12)
    json.dumps(ev.to_json())  # JSON-ready
    assert any("thesis-ekf" in v for v in ev.statistics["verdicts"])
    # a verdict states the raw and filtered numbers it compares
    raw, filt = ev.rows[0]["total_rmse_deg"], ev.rows[1]["total_rmse_deg"]
    assert any(f"{raw:.2f} deg -> {filt:.2f} deg" in v for v in ev.statistics["verdicts"])


def test_six_axis_estimates_are_heading_aligned(sim_log):
    log6 = ImuLog(
        t=sim_log.t, acc=sim_log.acc, gyr=sim_log.gyr, mag=None, q_ref=sim_log.q_ref, rate=100.0
    )
    ev = evaluate_log(log6, estimators=("thesis-ekf",), inputs=("raw",))
    assert ev.rows[0]["heading_aligned"] is True and ev.rows[0]["mag"] is False


def test_statistics_present_when_stats_module_is(sim_log):
    # long enough for several blocks beyond the error's autocorrelation time (tens of seconds)
    log = simulate(duration=400.0, rate=25.0, profile="slow-rotation", sensor="mpu6050", seed=3).log
    ev = evaluate_log(log, estimators=("thesis-ekf",), inputs=("raw", "filtered", "smoothed"))
    st = ev.statistics
    assert st["per_block"] is not None
    assert st["per_block"]["treatments"] == [
        "thesis-ekf/raw",
        "thesis-ekf/filtered",
        "thesis-ekf/smoothed",
    ]
    assert st["thesis_style"] is not None and "roll" in st["thesis_style"]
    # on the 60 s log the test cannot run, and the note says why instead of failing
    short = evaluate_log(sim_log, estimators=("thesis-ekf",), inputs=("raw", "filtered"))
    if short.statistics["per_block"] is None:
        assert "not run" in short.statistics["note"]


def test_no_reference_refused(sim_log):
    log = ImuLog(t=sim_log.t, acc=sim_log.acc, gyr=sim_log.gyr, mag=None, q_ref=None, rate=100.0)
    with pytest.raises(InputError, match="no reference orientation"):
        evaluate_log(log)
    with pytest.raises(InputError, match="unknown estimator"):
        evaluate_log(sim_log, estimators=("nope",))


# --- the commands -----------------------------------------------------------------------------


def _cli(argv: list[str]) -> int:
    from imulab.cli import attitude, evaluate

    p = argparse.ArgumentParser(prog="imulab")
    sub = p.add_subparsers(dest="command")
    attitude.register(sub)
    evaluate.register(sub)
    args = p.parse_args(argv)
    return int(args.func(args))


@pytest.fixture(scope="module")
def sim_file(tmp_path_factory, sim_log) -> str:
    path = tmp_path_factory.mktemp("att") / "sim.csv"
    write_csv(str(path), sim_log)
    return str(path)


def test_evaluate_json_is_the_contract(sim_file, capsys):
    assert _cli(["evaluate", sim_file, "--json", "--estimators", "thesis-ekf",
                 "--inputs", "raw,filtered"]) == 0  # fmt: skip
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"results", "statistics", "warnings"}  # the loader's warnings (issue 11)
    assert isinstance(out["warnings"], list)
    assert [set(r) for r in out["results"]] == [{"estimator", "input", *RMSE_FIELDS}] * 2
    assert all(math.isfinite(r["total_rmse_deg"]) for r in out["results"])


def test_evaluate_table(sim_file, capsys):
    assert _cli(["evaluate", sim_file, "--estimators", "thesis-ekf", "--inputs", "raw"]) == 0
    text = capsys.readouterr().out
    assert "thesis-ekf" in text and "total" in text and "inclin." in text


def test_attitude_writes_csv_and_summary(sim_file, tmp_path, capsys, sim_log):
    out = tmp_path / "att.csv"
    assert _cli(["attitude", sim_file, "-o", str(out), "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    # one default estimator everywhere (core, CLI, API, page): imulab
    assert summary["estimator"] == "imulab" and summary["errors"]["n_used"] > 0
    lines = out.read_text().splitlines()
    header = [ln for ln in lines if not ln.startswith("#")][0]
    assert header == "t,qw,qx,qy,qz,roll_deg,pitch_deg,yaw_deg"
    table = np.loadtxt(io.StringIO("\n".join(lines)), delimiter=",", comments="#", skiprows=3)
    assert table.shape == (sim_log.n, 8)
    np.testing.assert_allclose(np.linalg.norm(table[:, 1:5], axis=1), 1.0, atol=1e-8)


def test_bad_input_raises_input_error(tmp_path, sim_log):
    no_gyr = ImuLog(t=sim_log.t, acc=sim_log.acc, gyr=None, mag=None, q_ref=None, rate=100.0)
    path = tmp_path / "nogyr.csv"
    write_csv(str(path), no_gyr)
    with pytest.raises(InputError, match="no gyroscope"):
        _cli(["attitude", str(path), "-o", str(tmp_path / "o.csv")])
    no_ref = ImuLog(t=sim_log.t, acc=sim_log.acc, gyr=sim_log.gyr, mag=None, q_ref=None, rate=100.0)
    path2 = tmp_path / "noref.csv"
    write_csv(str(path2), no_ref)
    with pytest.raises(InputError, match="no reference"):
        _cli(["evaluate", str(path2)])


def test_main_exit_code_2_on_bad_input(tmp_path, sim_log, capsys):
    from imulab.cli import main

    no_ref = ImuLog(t=sim_log.t, acc=sim_log.acc, gyr=sim_log.gyr, mag=None, q_ref=None, rate=100.0)
    path = tmp_path / "noref.csv"
    write_csv(str(path), no_ref)
    code = main(["evaluate", str(path), "--json"])
    err = capsys.readouterr().err
    assert code == 2 and len(err.strip().splitlines()) == 1 and "no reference" in err
