"""Parquet logs read as their CSV is: the oracle is the loader on the same columns written as
CSV text (the same arrays bit for bit, units, warnings and messages), whatever the row groups
and batches; types other than numbers, timestamps and booleans are left out with a note."""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.csv as pacsv
import pyarrow.parquet as pq
import pytest

from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.io.formats import parquet
from imulab.io.loader import load
from imulab.sim import simulate

FIELDS = ("t", "acc", "gyr", "mag", "q_ref", "movement")


def _table(duration: float = 20.0) -> pa.Table:
    log = simulate(duration=duration, rate=100.0, profile="slow-rotation", seed=2).log
    cols: dict[str, object] = {"t": log.t}
    for group in ("acc", "gyr", "mag"):
        values = getattr(log, group)
        for i, axis in enumerate("xyz"):
            cols[f"{group}_{axis}"] = values[:, i]
    assert log.q_ref is not None
    for i, part in enumerate("wxyz"):
        cols[f"q{part}"] = log.q_ref[:, i]
    cols["movement"] = np.asarray(log.movement, dtype=bool)
    return pa.table(cols)


def _csv_of(table: pa.Table) -> bytes:
    buf = io.BytesIO()
    pacsv.write_csv(table, buf)
    return buf.getvalue()


def _write(tmp_path: Path, table: pa.Table, name: str = "log.parquet", **kw: object) -> Path:
    path = tmp_path / name
    pq.write_table(table, path, **kw)  # type: ignore[arg-type]
    return path


def _assert_same(a: ImuLog, b: ImuLog) -> None:
    for field in FIELDS:
        x, y = getattr(a, field), getattr(b, field)
        assert (x is None) == (y is None), field
        if x is not None:
            np.testing.assert_array_equal(x, y, err_msg=field)
    assert a.rate == b.rate and dict(a.units) == dict(b.units)
    assert dict(a.mapping) == dict(b.mapping)


@pytest.mark.parametrize("batch", [700, 1 << 16])
def test_a_parquet_log_is_its_csv(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, batch: int
) -> None:
    monkeypatch.setattr(parquet, "BATCH_ROWS", batch)  # 700: three chunks per row group
    table = _table()
    movement_as_int = table.set_column(
        table.schema.get_field_index("movement"),
        "movement",
        pa.array(table["movement"].to_numpy().astype(np.int8)),
    )
    want = load(_csv_of(movement_as_int), filename="log.csv")
    got = load(_write(tmp_path, table, row_group_size=2000))
    _assert_same(want, got)
    assert list(got.warnings) == list(want.warnings)
    assert got.meta["format"] == "parquet" and got.source == "log.parquet"
    # a buffer (an upload's bytes) and a mapping, as for any format
    data = (tmp_path / "log.parquet").read_bytes()
    mapped = load(
        data, filename="up.parquet", mapping={"mag_x": None, "mag_y": None, "mag_z": None}
    )
    assert mapped.mag is None and mapped.n == want.n


def test_named_columns_timestamps_and_other_types(tmp_path: Path) -> None:
    n = 3000
    rng = np.random.default_rng(1)
    gyr_deg = rng.normal(0.0, 0.5, (n, 3))
    stamp = 1_700_000_000_000_000 + np.arange(n, dtype=np.int64) * 10_000  # us, 100 Hz
    table = pa.table(
        {
            "time": pa.array(stamp, pa.timestamp("us", tz="UTC")),
            "Gyroscope X (deg/s)": gyr_deg[:, 0],
            "Gyroscope Y (deg/s)": gyr_deg[:, 1],
            "Gyroscope Z (deg/s)": gyr_deg[:, 2],
            "label": ["still"] * n,
        }
    )
    text = "time,Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s)\n" + "".join(
        f"{s * 1000},{float(x)!r},{float(y)!r},{float(z)!r}\n"
        for s, (x, y, z) in zip(stamp, gyr_deg, strict=True)
    )
    want = load(text.encode(), filename="log.csv")
    got = load(_write(tmp_path, table))
    _assert_same(want, got)
    assert got.units["gyr"] == "deg/s" and got.units["t"] == want.units["t"]
    assert any("non-numeric type left out: label" in w for w in got.warnings)


def test_bad_parquet_inputs_get_the_csv_messages(tmp_path: Path) -> None:
    table = _table(5.0)
    with pytest.raises(InputError, match="not a readable Parquet file"):
        load(b"PAR1" + b"\x00" * 100, filename="bad.parquet")
    with pytest.raises(InputError, match="no numeric column"):
        load(_write(tmp_path, pa.table({"a": ["x", "y"]}), "words.parquet"))
    empty = _write(tmp_path, table.slice(0, 0), "empty.parquet")
    with pytest.raises(InputError) as none:
        load(empty)
    with pytest.raises(InputError) as none_csv:
        load(_csv_of(table.slice(0, 0).drop_columns(["movement"])), filename="empty.csv")
    assert str(none.value) == str(none_csv.value).replace("empty.csv", "empty.parquet")
    acc = table["acc_x"].to_numpy().copy()
    acc[123] = np.nan
    holed = table.set_column(table.schema.get_field_index("acc_x"), "acc_x", pa.array(acc))
    with pytest.raises(InputError, match="acc_x") as nan:
        load(_write(tmp_path, holed, "nan.parquet"))
    as_text = holed.set_column(
        holed.schema.get_field_index("movement"),
        "movement",
        pa.array(holed["movement"].to_numpy().astype(np.int8)),
    )
    with pytest.raises(InputError) as nan_csv:
        load(_csv_of(as_text), filename="nan.csv")
    assert str(nan.value) == str(nan_csv.value).replace("nan.csv", "nan.parquet")  # same line
    with pytest.raises(InputError) as over:
        load(_write(tmp_path, table, "long.parquet"), max_rows=100)
    assert over.value.status_code == 413


def test_float32_columns_keep_their_values(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """float32 samples (a logger's own) arrive widened exactly, in every batch."""
    monkeypatch.setattr(parquet, "BATCH_ROWS", 512)
    table = _table(10.0)
    cols = {n: table[n] for n in table.column_names if n != "movement"}
    for group in ("acc", "gyr"):
        for axis in "xyz":
            cols[f"{group}_{axis}"] = pa.array(
                table[f"{group}_{axis}"].to_numpy().astype(np.float32)
            )
    log = load(_write(tmp_path, pa.table(cols)))
    assert log.acc is not None and log.gyr is not None
    for group, got in (("acc", log.acc), ("gyr", log.gyr)):
        want = np.stack([cols[f"{group}_{a}"].to_numpy().astype(np.float64) for a in "xyz"], 1)
        np.testing.assert_array_equal(got, want)
