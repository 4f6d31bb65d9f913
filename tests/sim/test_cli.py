"""``imulab simulate``: the CSV, its comment header, the truth side file, bad arguments."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest

from imulab.cli import main
from imulab.cli.simulate import truth_path
from imulab.io import loader
from imulab.sim import simulate

HEADER = "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z,qw,qx,qy,qz,movement"


def _lines(path: Path) -> list[str]:
    opener = gzip.open if path.suffix == ".gz" else open
    with opener(path, "rt") as fh:  # type: ignore[operator]
        return fh.read().splitlines()


@pytest.mark.parametrize("name", ["out.csv", "out.csv.gz"])
def test_simulate_writes_csv_comments_and_truth(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], name: str
) -> None:
    out = tmp_path / name
    argv = ["simulate", "--duration", "5", "--rate", "100", "--profile", "auv"]
    argv += ["--sensor", "phone", "--seed", "3", "--disturbance", "1:3:40", "-o", str(out)]
    assert main([*argv, "--json"]) == 0
    summary = json.loads(capsys.readouterr().out)
    side = tmp_path / "out.truth.json"
    assert summary["truth"] == str(side) and summary["n"] == 500
    lines = _lines(out)
    comments = [line for line in lines if line.startswith("#")]
    body = [line for line in lines if not line.startswith("#")]
    assert body[0] == HEADER and len(body) == 501
    text = "\n".join(comments)
    assert "simulated:auv/phone/seed=3" in text and "white N = " in text
    assert "bias instability B = " in text and "rate random walk K = " in text
    truth = json.loads(side.read_text())
    expected = simulate(5.0, 100.0, "auv", "phone", seed=3, disturbance=None).params
    for sensor in ("acc", "gyr", "mag"):
        for key in ("white", "bias_instability", "random_walk", "bias", "misalignment"):
            assert truth[sensor][key] == expected[sensor][key]
    assert truth["disturbances"][0]["field_ut"] == [40.0, 0.0, 0.0]
    # the numbers are the simulated log
    row = np.array([float(v) for v in body[1 + 250].split(",")])
    sim = simulate(5.0, 100.0, "auv", "phone", seed=3)
    np.testing.assert_allclose(row[4:7], sim.log.gyr[250], rtol=1e-12)
    np.testing.assert_allclose(row[10:14], sim.log.q_ref[250], rtol=1e-12)


def test_loader_reads_the_simulated_log_back(tmp_path: Path) -> None:
    out = tmp_path / "log.csv"
    assert main(["simulate", "--duration", "3", "--rate", "50", "-o", str(out)]) == 0
    log = loader.load(out)
    sim = simulate(3.0, 50.0, "static", "mpu6050", seed=0).log
    for name in ("acc", "gyr", "mag", "q_ref"):
        np.testing.assert_allclose(getattr(log, name), getattr(sim, name), rtol=1e-12, atol=0)
    np.testing.assert_array_equal(log.movement, sim.movement)


def test_truth_path_names() -> None:
    assert truth_path("a/b.csv") == Path("a/b.truth.json")
    assert truth_path("b.CSV.GZ") == Path("b.truth.json")
    assert truth_path("b.dat") == Path("b.dat.truth.json")


@pytest.mark.parametrize(
    ("args", "word"),
    [
        (["--duration", "0"], "duration"),
        (["--duration", "-3"], "duration"),
        (["--duration", "abc"], "--duration"),
        (["--rate", "0"], "rate"),
        (["--profile", "rocket"], "profile"),
        (["--sensor", "bno055"], "preset"),
        (["--seed", "x"], "--seed"),
        (["--seed", "-2"], "seed"),
        (["--dip", "120"], "dip"),
        (["--disturbance", "3:1:20"], "disturbance"),
        (["--disturbance", "3:4"], "T0:T1:UT"),
    ],
)
def test_bad_arguments_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], args: list[str], word: str
) -> None:
    out = tmp_path / "x.csv"
    assert main(["simulate", *args, "-o", str(out)]) == 2
    captured = capsys.readouterr()
    lines = [line for line in captured.err.splitlines() if line.strip()]
    assert len(lines) == 1 and word in lines[0], captured.err
    assert captured.out == "" and not out.exists()
