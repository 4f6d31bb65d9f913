"""Which Parquet logs `imulab allan` streams, and that every one gets the numbers and warnings
of the loader's reading of the same file (its CSV's): a stream only for imulab's SI layout, as
the loader reads the first rows; time in microseconds, g and deg/s, a renamed axis, times that
go back past the first rows, a one-column log with t in microseconds."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

import imulab
from imulab.cli import allan_parquet, main
from imulab.core.allan import allan_deviation

N, FS = 30_000, 100.0


@pytest.fixture(autouse=True)
def short_head(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(allan_parquet, "HEAD_ROWS", 5_000)  # these logs are long for it


def _log(t: np.ndarray, acc: np.ndarray, gyr: np.ndarray, names: tuple[str, ...] = ()) -> pa.Table:
    cols = {"t": t} | {f"acc_{a}": acc[:, i] for i, a in enumerate("xyz")}
    cols |= {f"gyr_{a}": gyr[:, i] for i, a in enumerate("xyz")}
    table = pa.table(cols)
    return table.rename_columns(list(names)) if names else table


def _signals(seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    acc = 0.01 * rng.standard_normal((N, 3)) + np.array([0.0, 0.0, 9.81])
    return np.arange(N) / FS, acc, 1e-3 * rng.standard_normal((N, 3))


def _allan_json(path: Path, capsys: pytest.CaptureFixture[str]) -> dict:
    assert main(["allan", str(path), "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def _assert_loader_numbers(path: Path, doc: dict) -> None:
    """doc's warnings and samples are those of the loader's reading of path; its rate too, or
    (streamed) the median step of the first rows', within a rounding of the loader's."""
    log = imulab.load(path)
    assert doc["rate"] == pytest.approx(log.rate, rel=1e-12)
    assert doc["warnings"] == list(log.warnings)
    for name in ("acc", "gyr"):
        ref = allan_deviation(log.sensor(name), doc["rate"])
        assert np.array_equal(np.array(doc["sensors"][name]["adev"]).T, ref.adev)


def test_the_si_layout_and_time_in_microseconds_are_streamed_as_the_loader_reads_them(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t, acc, gyr = _signals()
    for name, scale in (("si", 1.0), ("t_us", 1e6)):
        path = tmp_path / f"{name}.parquet"
        pq.write_table(_log(t * scale, acc, gyr), path, row_group_size=4_000)
        assert allan_parquet.stream_plan(path, None) is not None
        doc = _allan_json(path, capsys)
        _assert_loader_numbers(path, doc)
        assert doc["n"] == N and doc["rate"] == pytest.approx(FS, rel=1e-9)
    assert any("read as us" in w for w in doc["warnings"])


def test_units_other_than_si_and_a_renamed_axis_go_to_the_loader(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t, acc, gyr = _signals(1)
    raw = tmp_path / "raw.parquet"  # acc in g, gyr in deg/s with a bias: named as imulab's
    pq.write_table(_log(t, acc / 9.80665, np.rad2deg(gyr) + 0.5), raw)
    renamed = tmp_path / "renamed.parquet"
    names = ("t", "AccX", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z")
    pq.write_table(_log(t, acc, gyr, names), renamed)
    for path in (raw, renamed):
        assert allan_parquet.stream_plan(path, None) is None
        _assert_loader_numbers(path, _allan_json(path, capsys))
    doc = _allan_json(raw, capsys)
    assert any("converted from deg/s" in w for w in doc["warnings"])
    ref = allan_deviation(acc, FS).adev  # the renamed axis is x, in its place
    np.testing.assert_allclose(
        np.array(_allan_json(renamed, capsys)["sensors"]["acc"]["adev"]).T, ref, rtol=1e-9
    )


def test_time_going_back_past_the_first_rows_is_refused_with_its_row(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t, acc, gyr = _signals(2)
    for bad, what in ((1.0, "does not increase"), (np.nan, "is not a number")):
        back = t.copy()
        back[20_000] = bad
        path = tmp_path / "back.parquet"
        pq.write_table(_log(back, acc, gyr), path, row_group_size=4_000)
        assert allan_parquet.stream_plan(path, None) is not None  # the first rows are fine
        assert main(["allan", str(path)]) == 2
        err = capsys.readouterr().err
        assert f"time {what} at row 20,001" in err and "Traceback" not in err, err


def test_a_one_column_log_reads_its_time_unit_as_the_loader_guesses_it(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    y = 1e-3 * np.random.default_rng(3).standard_normal(N)
    path = tmp_path / "lone.parquet"
    pq.write_table(pa.table({"t": np.arange(N) * 1e4, "gyr_x": y}), path)  # t in us
    doc = _allan_json(path, capsys)
    assert doc["rate"] == pytest.approx(FS, rel=1e-12)
    assert any("read as us" in w for w in doc["warnings"])
    want = allan_deviation(y, doc["rate"]).adev
    assert np.array_equal(np.array(doc["sensors"]["gyr"]["adev"][0]), want)


def test_a_magnetometer_is_streamed_when_read_as_it_stands_and_left_out_when_held(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    t, acc, gyr = _signals(4)
    rng = np.random.default_rng(5)
    mag = 0.3 * rng.standard_normal((N, 3)) + np.array([20.0, 0.0, -40.0])  # uT, every sample
    held = np.repeat(mag[::5], 5, axis=0)[:N]  # a new value every fifth sample
    for name, values in (("own", mag), ("held", held)):
        table = _log(t, acc, gyr)
        for i, a in enumerate("xyz"):
            table = table.append_column(f"mag_{a}", pa.array(values[:, i]))
        path = tmp_path / f"{name}.parquet"
        pq.write_table(table, path)
        assert allan_parquet.stream_plan(path, None) is not None
        doc = _allan_json(path, capsys)
        if name == "own":
            want = allan_deviation(imulab.load(path).mag, doc["rate"]).adev
            assert np.array_equal(np.array(doc["sensors"]["mag"]["adev"]).T, want)
        else:
            assert "mag" not in doc["sensors"]
            assert any("mag is left out of the streamed reading" in w for w in doc["warnings"])
