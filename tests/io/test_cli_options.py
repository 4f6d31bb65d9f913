"""The shared log options (cli/loadopts.py) and ``imulab info``: a file the loader cannot read
alone gets one message naming the option, and with that option it loads."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from imulab.cli import main

G0 = 9.80665
DEG = math.pi / 180.0
INFO_KEYS = {
    "format",
    "n",
    "rate_hz",
    "duration_s",
    "sensors",
    "mapping",
    "units",
    "frame",
    "reference",
    "warnings",
}


def _ximu(tmp_path: Path, n: int = 600) -> Path:
    """x-IMU layout without a time column: packet number, gyro (deg/s), accelerometer (g)."""
    rng = np.random.default_rng(12)
    gyr = 0.5 + 0.05 * rng.standard_normal((n, 3))
    acc = np.array([0.0, 0.0, 1.0]) + 0.001 * rng.standard_normal((n, 3))
    header = "Packet number,Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),"
    header += "Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)"
    rows = [",".join([str(i), *(f"{v:.6f}" for v in (*gyr[i], *acc[i]))]) for i in range(n)]
    path = tmp_path / "ximu.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    return path


def _info(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, dict, str]:
    code = main(["info", *args, "--json"])
    out = capsys.readouterr()
    return code, (json.loads(out.out) if code == 0 else {}), out.err


def test_a_log_without_time_names_the_option_then_loads_with_it(tmp_path, capsys) -> None:
    path = _ximu(tmp_path)
    code, _, err = _info(capsys, str(path))
    assert code == 2 and err.count("\n") == 1
    assert "--rate HZ" in err and "--map t=COLUMN" in err and "mapping=" not in err
    code, info, err = _info(capsys, str(path), "--rate", "256")
    assert code == 0
    assert INFO_KEYS <= set(info)
    assert info["n"] == 600 and info["rate_hz"] == 256.0
    assert info["units"] == {"t": "none", "acc": "g", "gyr": "deg/s", "mag": None}
    assert info["sensors"] == ["acc", "gyr"] and info["frame"] == "enu" and not info["reference"]
    assert any("t = i / 256 Hz" in w for w in info["warnings"])
    assert "warning: no time column" in err  # the warnings reach stderr too


def test_map_units_and_mapping_file_build_the_api_object(tmp_path, capsys) -> None:
    path = _ximu(tmp_path)
    # a header that says g: an override that contradicts it is refused, naming both units
    code, _, err = _info(capsys, str(path), "--rate", "100", "--units", "acc=mg")
    assert code == 2 and "contradicts the header" in err and "'g'" in err
    silent = tmp_path / "silent.csv"  # the same numbers under unit-less names: mg applies
    lines = path.read_text().splitlines()
    silent.write_text("\n".join(["n,gx,gy,gz,ax,ay,az", *lines[1:]]) + "\n")
    code, info, _ = _info(
        capsys, str(silent), "--rate", "100", "--map", "gyr_x=", "--units", "acc=mg"
    )
    assert code == 0 and info["sensors"] == ["acc"] and info["units"]["acc"] == "mg"
    spec = tmp_path / "m.json"
    spec.write_text(json.dumps({"rate": 100, "gyr_x": None}))
    code, info2, _ = _info(capsys, str(path), "--mapping", str(spec))
    assert code == 0 and info2["sensors"] == ["acc"] and info2["units"]["acc"] == "g"
    for bad, words in (
        (["--map", "gyro=x"], "unknown channel 'gyro'"),
        (["--units", "acc"], "KEY=VALUE"),
        (["--rate", "-1"], "positive"),
        (["--frame", "nwu"], "enu or ned"),
    ):
        code, _, err = _info(capsys, str(path), *bad)
        assert code == 2 and words in err and err.count("\n") == 1


def test_headerless_file_with_columns(tmp_path, capsys) -> None:
    rng = np.random.default_rng(13)
    n = 300
    table = np.column_stack(
        [np.arange(n) / 50.0, rng.standard_normal((n, 2)), 9.8 + 0 * np.ones(n)]
    )
    path = tmp_path / "dump.txt"
    path.write_text("\n".join(" ".join(f"{v:.6f}" for v in r) for r in table) + "\n")
    code, _, err = _info(capsys, str(path))
    assert code == 2 and "--columns" in err
    code, info, _ = _info(capsys, str(path), "--columns", "t,acc_x,acc_y,acc_z")
    assert code == 0 and info["n"] == n and info["mapping"]["acc_z"] == "acc_z"


def test_every_reading_command_prints_the_loader_warnings(tmp_path, capsys) -> None:
    path = _ximu(tmp_path)
    out = tmp_path / "att.csv"
    assert main(["attitude", str(path), "--rate", "100", "-o", str(out), "--json"]) == 0
    cap = capsys.readouterr()
    summary = json.loads(cap.out)
    assert any("no time column" in w for w in summary["warnings"])
    assert "imulab attitude: warning: no time column" in cap.err
    assert (
        main(["filter", str(path), "--rate", "100", "-o", str(tmp_path / "f.csv"), "--json"]) == 0
    )
    cap = capsys.readouterr()
    assert any("acc converted from g" in w for w in json.loads(cap.out)["warnings"])
