"""write_csv / to_csv_bytes: exact round trip through load, gzip, safe cells."""

from __future__ import annotations

import gzip
import io
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.export import to_csv_bytes, write_csv
from imulab.io.loader import load

FIELDS = ("t", "acc", "gyr", "mag", "q_ref", "movement")


def _log(n: int = 500, seed: int = 0, mag_unit: str = "uT") -> ImuLog:
    rng = np.random.default_rng(seed)
    t = np.cumsum(rng.uniform(0.004, 0.006, n))
    t -= t[0]
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    q[10:20] = np.nan
    acc = rng.standard_normal((n, 3)) * 10.0 ** rng.integers(-12, 12, (n, 3))
    acc[0] = [5e-324, -0.0, 1.7976931348623157e308]  # subnormal, negative zero, largest double
    return ImuLog(
        t=t,
        acc=acc,
        gyr=rng.standard_normal((n, 3)),
        mag=rng.standard_normal((n, 3)) * 40.0,
        q_ref=q,
        rate=1.0 / float(np.median(np.diff(t))),
        movement=rng.random(n) > 0.5,
        units={"t": "s", "acc": "m/s^2", "gyr": "rad/s", "mag": mag_unit},
    )


def _assert_same(a: ImuLog, b: ImuLog) -> None:
    for name in FIELDS:
        x, y = getattr(a, name), getattr(b, name)
        assert (x is None) == (y is None), name
        if x is not None:
            assert_array_equal(x, y, err_msg=name)  # exact: bit-for-bit float equality
            assert x.dtype == y.dtype, name
    assert np.signbit(a.acc[0, 1]) == np.signbit(b.acc[0, 1])  # -0.0 survives
    assert a.rate == b.rate


@pytest.mark.parametrize("name", ["out.csv", "out.csv.gz"])
def test_round_trip_is_exact(tmp_path: Path, name: str) -> None:
    log = _log()
    path = tmp_path / name
    write_csv(path, log, comments=["made by a test"])
    assert (path.read_bytes()[:2] == b"\x1f\x8b") == name.endswith(".gz")
    back = load(path)
    _assert_same(log, back)
    assert back.units["mag"] == "uT"


def test_buffer_bytes_and_layout() -> None:
    log = _log(50)
    buf = io.BytesIO()
    write_csv(buf, log, extra={"roll_deg": np.arange(50.0), "flag": np.ones(50, bool)})
    data = buf.getvalue()
    assert data == to_csv_bytes(log, extra={"roll_deg": np.arange(50.0), "flag": np.ones(50, bool)})
    lines = data.decode().splitlines()
    assert lines[0] == "# units: t=s acc=m/s^2 gyr=rad/s mag=uT"
    assert lines[1] == (
        "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z,qw,qx,qy,qz,movement,roll_deg,flag"
    )
    _assert_same(log, load(data))
    only_acc = ImuLog(t=log.t, acc=log.acc, gyr=None, mag=None, q_ref=None, rate=log.rate)
    text = to_csv_bytes(only_acc).decode()
    assert text.splitlines()[:2] == ["# units: t=s acc=m/s^2", "t,acc_x,acc_y,acc_z"]
    _assert_same(only_acc, load(text.encode()))


def test_unknown_mag_unit_survives_the_round_trip() -> None:
    log = _log(40, mag_unit="unknown")
    back = load(to_csv_bytes(log))
    assert back.units["mag"] == "unknown"
    assert_array_equal(back.mag, log.mag)


def test_cells_cannot_start_a_formula() -> None:
    log = _log(30)
    data = to_csv_bytes(log, comments=['=HYPERLINK("x")\r\n+cmd', "line\nbreak", "@sum"])
    lines = data.decode().splitlines()
    assert lines[:3] == ['# =HYPERLINK("x") +cmd', "# line break", "# @sum"]
    assert lines[4].startswith("t,acc_x")
    for line in lines[5:]:
        for cell in line.split(","):
            float(cell)  # every data cell is a number
    with pytest.raises(InputError, match="extra column name '=cmd'"):
        to_csv_bytes(log, extra={"=cmd": np.zeros(30)})
    with pytest.raises(InputError, match=r"extra column 'x' has shape \(3,\), expected \(30,\)"):
        to_csv_bytes(log, extra={"x": np.zeros(3)})
    for name in ("acc_x", "movement", "gx", "Time"):  # names the loader would take as channels
        with pytest.raises(InputError, match="clashes"):
            to_csv_bytes(log, extra={name: np.zeros(30)})
    with pytest.raises(InputError, match="must be numeric"):
        to_csv_bytes(log, extra={"label": np.array(["a"] * 30)})


def test_gzip_output_is_deterministic(tmp_path: Path) -> None:
    log = _log(100)
    write_csv(tmp_path / "a.csv.gz", log)
    write_csv(tmp_path / "b.csv.gz", log)
    assert (tmp_path / "a.csv.gz").read_bytes() == (tmp_path / "b.csv.gz").read_bytes()
    assert gzip.decompress((tmp_path / "a.csv.gz").read_bytes()) == to_csv_bytes(log)


def test_unwritable_path_is_an_input_error(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="cannot write .*absent.*out.csv"):
        write_csv(tmp_path / "absent" / "out.csv", _log(20))
