"""`imulab allan`: the magnetometer as the dashboard and `--plot` draw it (its own updates when
held, in uT or the source's unit when unknown); one or two taus give the ADEV without noise
terms; averaging times moved to whole samples are named."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import imulab
from imulab.cli import main
from imulab.core.allan import allan_deviation
from imulab.io.export import write_csv
from imulab.sim import simulate


def test_the_magnetometer_is_in_the_table_and_the_json(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "s.csv"
    write_csv(path, simulate(duration=60.0, rate=50.0, profile="static", seed=3).log)
    assert main(["allan", str(path), "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    log = imulab.load(path)
    mag, rate = log.own_samples("mag")
    assert doc["sensors"]["mag"]["unit"] == "uT"
    want = allan_deviation(mag, rate).adev
    assert np.array_equal(np.array(doc["sensors"]["mag"]["adev"]).T, want)
    assert main(["allan", str(path)]) == 0
    text = capsys.readouterr().out
    assert "== mag [uT] overlapping Allan deviation" in text and "uT/sqrt(Hz)" in text


def test_a_magnetometer_of_unknown_unit_is_labelled_so(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    rng = np.random.default_rng(0)
    rows = ["t,mag_x,mag_y,mag_z"] + [
        f"{i / 100},{a:.6f},{b:.6f},{c:.6f}"
        for i, (a, b, c) in enumerate(rng.normal(0.0, 1.0, (2000, 3)) + [2000.0, 0.0, -4000.0])
    ]
    path = tmp_path / "counts.csv"
    path.write_text("\n".join(rows) + "\n")
    assert imulab.load(path, {"units": {"mag": "unknown"}}).units["mag"] == "unknown"
    assert main(["allan", str(path), "--units", "mag=unknown"]) == 0
    assert "== mag [source unit]" in capsys.readouterr().out


def test_one_or_two_taus_give_the_adev_without_noise_terms_and_rounding_is_said(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    path = tmp_path / "s.csv"
    write_csv(path, simulate(duration=60.0, rate=50.0, profile="static", seed=4).log)
    log = imulab.load(path)
    assert main(["allan", str(path), "--json", "--taus", "1,0.5"]) == 0
    gyr = json.loads(capsys.readouterr().out)["sensors"]["gyr"]
    want = allan_deviation(log.gyr, log.rate, np.array([0.5, 1.0]))
    assert np.array_equal(np.array(gyr["adev"]).T, want.adev)
    assert gyr["fitted"] is False and gyr["noise"]["white"] == [None, None, None]
    assert any("not fitted: 2 taus (the fit needs at least 3)" in n for n in gyr["notes"])
    assert main(["allan", str(path), "--taus", "1,0.5", "--kalibr", str(tmp_path / "k.yaml")]) == 2
    assert "needs the noise terms" in capsys.readouterr().err
    assert main(["allan", str(path), "--json", "--taus", "0.03,0.1,1,2"]) == 0
    notes = json.loads(capsys.readouterr().out)["sensors"]["acc"]["notes"]
    assert any("rounded to whole samples at 50 Hz" in n and "0.03 -> 0.04 s" in n for n in notes)
    assert main(["allan", str(path), "--json", "--taus", "0.04,0.1,1,2"]) == 0
    notes = json.loads(capsys.readouterr().out)["sensors"]["acc"]["notes"]
    assert not any("rounded" in n for n in notes)  # every one a whole number of samples
