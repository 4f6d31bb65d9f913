"""``imulab batch`` on generated fleets: every row equals ``imulab allan --json`` on its log.

The distributed test starts a real ``dask scheduler`` and two ``dask worker`` processes on
loopback; the local-cluster test uses the default cluster. Logs are short simulated static
recordings of several sensor presets, with a few broken files among them.
"""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

import imulab
from imulab.cli import main
from imulab.core.spec import parse_spec
from imulab.errors import InputError
from imulab.io.export import write_csv
from imulab.service.batch import apply_spec, expand_paths, report, run_batch
from imulab.sim import simulate

PRESETS = ("mpu6050", "adis16405", "phone")
BROKEN = {
    "empty.csv": "",
    "header_only.csv": "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n",
    "text.csv": "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z\n"
    + "".join(f"{i / 100},0,0,9.8,0,0,{'abc' if i == 7 else 0}\n" for i in range(50)),
}


def make_fleet(folder: Path, n_good: int) -> list[Path]:
    """``n_good`` 40 s static logs at 50 Hz cycling through PRESETS, plus the BROKEN files."""
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for i in range(n_good):
        preset = PRESETS[i % len(PRESETS)]
        sim = simulate(duration=40.0, rate=50.0, profile="static", sensor=preset, seed=i)
        path = folder / f"unit{i:02d}_{preset}.csv"
        write_csv(path, sim.log)
        paths.append(path)
    for name, text in BROKEN.items():
        (folder / name).write_text(text)
        paths.append(folder / name)
    return paths


def allan_json(path: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    capsys.readouterr()
    assert main(["allan", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def check_rows_against_allan(frame: pd.DataFrame, fleet: list[Path], capsys) -> None:
    """Each ok row's terms and sigmas equal the single-log CLI's numbers exactly."""
    for path in fleet:
        rows = frame[frame["path"] == str(path)]
        if path.name in BROKEN:
            assert len(rows) == 1 and rows["status"].iloc[0] == "error"
            assert path.name in rows["error"].iloc[0]
            continue
        assert set(rows["status"]) == {"ok"}
        ref = allan_json(path, capsys)
        assert rows["n"].iloc[0] == ref["n"] and rows["rate_hz"].iloc[0] == ref["rate"]
        for sensor, s in ref["sensors"].items():
            for a, axis in enumerate("xyz"):
                row = rows[(rows["sensor"] == sensor) & (rows["axis"] == axis)].iloc[0]
                for term in ("quantization", "white", "bias_instability", "random_walk"):
                    want = s["noise"][term][a]
                    got = row[term]
                    assert (want is None and pd.isna(got)) or got == want, (path, sensor, term)
                    rel = s["noise"]["relative_error"][term][a]
                    if want is not None and rel is not None:
                        assert math.isclose(row[f"{term}_sigma"], want * rel, rel_tol=1e-12)


def test_local_cluster_matches_single_log_cli(tmp_path, capsys):
    fleet = make_fleet(tmp_path / "logs", 6)
    out = tmp_path / "results.parquet"
    frame = run_batch([tmp_path / "logs"], out=out, workers=2)
    assert frame["path"].nunique() == len(fleet)
    check_rows_against_allan(frame, fleet, capsys)
    assert pd.read_parquet(out).shape[0] == len(frame)


def test_rerun_skips_known_logs_and_retries_failures(tmp_path):
    fleet = make_fleet(tmp_path / "logs", 3)
    out = tmp_path / "results.parquet"
    first = run_batch([tmp_path / "logs"], out=out, workers=1)
    make_fleet(tmp_path / "logs", 4)  # one more unit; the first three are unchanged
    calls = []
    second = run_batch(
        [tmp_path / "logs"], out=out, workers=1, progress=lambda d, t: calls.append(d)
    )
    assert calls[-1] == len(fleet) + 1
    ok_first = first[first["status"] == "ok"].reset_index(drop=True)
    ok_second = second[second["status"] == "ok"]
    assert ok_second["path"].nunique() == 4
    kept = ok_second[ok_second["path"].isin(ok_first["path"])].reset_index(drop=True)
    pd.testing.assert_frame_equal(kept, ok_first)  # reused, not recomputed differently
    assert second[second["status"] == "error"]["path"].nunique() == len(BROKEN)
    assert pd.read_parquet(out).shape[0] == len(second)


def test_spec_pass_fail_and_report(tmp_path):
    make_fleet(tmp_path / "logs", 3)
    frame = run_batch([tmp_path / "logs"], workers=1)
    # A gyro white-noise limit between the quietest preset's worst unit and the next preset's
    # best unit passes exactly the units of the quietest preset.
    gyr = frame[(frame["sensor"] == "gyr") & (frame["status"] == "ok")]
    by_unit = gyr.groupby("path")["white"].max()
    preset = by_unit.index.str.extract(r"_(\w+)\.csv$", expand=False).to_numpy()
    by_preset = by_unit.groupby(preset).agg(["min", "max"]).sort_values("max")
    best, runner_up = by_preset.index[0], by_preset.index[1]
    assert by_preset.loc[best, "max"] < by_preset.loc[runner_up, "min"]
    middle = math.sqrt(by_preset.loc[best, "max"] * by_preset.loc[runner_up, "min"])
    limits = parse_spec(
        {"gyr": {"white": {"max": middle * 180 / math.pi * 60, "unit": "deg/sqrt(h)"}}}
    )
    judged = apply_spec(frame, limits)
    per_unit = judged[judged["sensor"] == "gyr"].groupby("path")["pass"].agg(lambda s: all(s))
    assert per_unit[per_unit.index.str.contains(best)].all()
    assert not per_unit[~per_unit.index.str.contains(best)].any()
    assert judged[judged["sensor"] == "acc"]["pass"].isna().all()  # no acc limit: not judged
    text = report(judged)
    assert "1 pass, 2 fail" in text and "FAIL" in text and "3 failed" in text


def test_the_results_file_holds_the_spec_verdicts_and_a_bad_folder_is_refused_first(
    tmp_path, capsys
):
    make_fleet(tmp_path / "logs", 2)
    out = tmp_path / "fleet.parquet"
    limits = parse_spec({"gyr": {"white": {"max": 1.0, "unit": "deg/sqrt(h)"}}})
    frame = run_batch([tmp_path / "logs"], out=out, workers=1, limits=limits)
    stored = pd.read_parquet(out)
    assert {"pass_gyr_white", "pass"} <= set(stored.columns)
    pd.testing.assert_series_equal(
        stored["pass"].astype(object), frame["pass"].astype(object), check_names=False
    )
    again = run_batch([tmp_path / "logs"], out=out, workers=1)  # no spec: rows reused, no verdicts
    assert "pass" not in again.columns and len(again) == len(frame)
    for bad, what in ((tmp_path / "none" / "f.parquet", "does not exist"), (tmp_path, "folder")):
        with pytest.raises(InputError, match=what):
            run_batch([tmp_path / "logs"], out=bad, workers=1)
        capsys.readouterr()
        assert main(["batch", str(tmp_path / "logs"), "-o", str(bad), "--workers", "1"]) == 2
        err = capsys.readouterr().err
        assert what in err and "Traceback" not in err, err


def test_spec_errors_name_the_entry():
    with pytest.raises(InputError, match=r"gyr\.white: unknown unit 'furlong'"):
        parse_spec({"gyr": {"white": {"max": 1, "unit": "furlong"}}})
    with pytest.raises(InputError, match="unknown term 'whte'"):
        parse_spec({"gyr": {"whte": {"max": 1, "unit": "deg/sqrt(h)"}}})
    with pytest.raises(InputError, match="positive"):
        parse_spec({"acc": {"white": {"max": -1, "unit": "ug/sqrt(Hz)"}}})


def test_spec_units_closed_form():
    (arw,) = parse_spec({"gyr": {"white": {"max": 0.3, "unit": "deg/sqrt(h)"}}})
    assert math.isclose(arw.max_si, 0.3 * math.pi / 180 / 60, rel_tol=1e-15)
    (vrw,) = parse_spec({"acc": {"white": {"max": 100, "unit": "ug/sqrt(Hz)"}}})
    assert math.isclose(vrw.max_si, 100e-6 * 9.80665, rel_tol=1e-15)
    (bias,) = parse_spec({"gyr": {"bias_instability": {"max": 10, "unit": "deg/h"}}})
    assert math.isclose(bias.max_si, 10 * math.pi / 180 / 3600, rel_tol=1e-15)


def test_paths_that_name_nothing_are_an_error(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        expand_paths([tmp_path / "nope" / "*.csv"])


def _wait_for(path: Path, seconds: float) -> None:
    deadline = time.monotonic() + seconds
    while not path.exists():
        if time.monotonic() > deadline:
            raise TimeoutError(f"{path} not written within {seconds} s")
        time.sleep(0.2)


@pytest.fixture
def dask_cluster(tmp_path):
    """A real scheduler and two single-threaded workers on 127.0.0.1; yields its address."""
    bindir = Path(sys.executable).parent
    env = dict(os.environ)
    # the workers import the imulab this test imported (the installed wheel in CI, the source
    # tree with its built extension in development)
    env["PYTHONPATH"] = os.pathsep.join([str(Path(imulab.__file__).parents[1]), *sys.path])
    sched_file = tmp_path / "scheduler.json"
    procs = [
        subprocess.Popen(
            [str(bindir / "dask"), "scheduler", "--host", "127.0.0.1", "--port", "0",
             "--no-dashboard", "--scheduler-file", str(sched_file)],
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
        )
    ]  # fmt: skip
    try:
        _wait_for(sched_file, 60)
        for _ in range(2):
            procs.append(
                subprocess.Popen(
                    [str(bindir / "dask"), "worker", "--scheduler-file", str(sched_file),
                     "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
                    env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                )
            )  # fmt: skip
        address = json.loads(sched_file.read_text())["address"]
        from dask.distributed import Client

        with Client(address, timeout="60s") as client:
            client.wait_for_workers(2, timeout=90)
        yield address
    finally:
        for p in procs[::-1]:
            p.terminate()
        for p in procs:
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def test_cli_on_a_real_scheduler_with_two_workers(dask_cluster, tmp_path, capsys):
    fleet = make_fleet(tmp_path / "logs", 47)  # 47 + 3 broken = 50 logs
    out = tmp_path / "fleet.parquet"
    code = main(["batch", str(tmp_path / "logs" / "*.csv"), "-o", str(out),
                 "--scheduler", dask_cluster, "--quiet"])  # fmt: skip
    assert code == 0
    assert "50 logs (3 failed)" in capsys.readouterr().out
    frame = pd.read_parquet(out)
    assert frame["path"].nunique() == 50
    check_rows_against_allan(frame, fleet, capsys)
