"""`imulab allan` reports the magnetometer as the dashboard and `--plot` draw it: its ADEV from
its own updates when it is held, in uT (or the source's unit when that is unknown)."""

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
