"""pandas in and out: imulab.load(DataFrame) and ImuLog.to_pandas()."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from numpy.testing import assert_array_equal

import imulab
from imulab.errors import InputError

G0 = 9.80665


def _log() -> imulab.ImuLog:
    rng = np.random.default_rng(11)
    n = 400
    lines = ["t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,movement"]
    t = np.arange(n) / 100.0
    acc = np.array([0.0, 0.0, G0]) + 0.02 * rng.standard_normal((n, 3))
    gyr = 0.001 * rng.standard_normal((n, 3))
    for i in range(n):
        lines.append(
            ",".join([repr(float(t[i])), *map(repr, map(float, (*acc[i], *gyr[i]))), str(i % 2)])
        )
    return imulab.load(("\n".join(lines) + "\n").encode())


def test_round_trip_through_a_dataframe_is_exact() -> None:
    log = _log()
    df = log.to_pandas()
    assert list(df.columns) == [
        "t",
        "acc_x",
        "acc_y",
        "acc_z",
        "gyr_x",
        "gyr_y",
        "gyr_z",
        "movement",
    ]
    back = imulab.load(df)
    for name in ("t", "acc", "gyr", "movement"):
        assert_array_equal(getattr(back, name), getattr(log, name), err_msg=name)


def test_a_dataframe_takes_the_same_mapping_options() -> None:
    log = _log()
    df = pd.DataFrame(
        {
            "stamp": pd.to_datetime(
                1_700_000_000_000_000_000 + np.round(log.t * 1e9).astype("int64")
            ),
            "AX": log.acc[:, 0] / G0,
            "AY": log.acc[:, 1] / G0,
            "AZ": log.acc[:, 2] / G0,
        }
    ).set_index("stamp")
    back = imulab.load(
        df,
        mapping={"t": "stamp", "acc_x": "AX", "acc_y": "AY", "acc_z": "AZ", "units": {"acc": "g"}},
    )
    assert back.units["t"] == "ns" and back.units["acc"] == "g"
    np.testing.assert_allclose(back.acc, log.acc, rtol=1e-15)
    np.testing.assert_allclose(back.t, log.t, atol=1e-9)


def test_a_bad_frame_is_named_by_its_row_position_not_a_csv_line() -> None:
    n = 100
    cols = {"t": np.arange(n) / 100.0}
    cols |= {f"acc_{a}": np.full(n, 9.81 if a == "z" else 0.0) for a in "xyz"}
    df = pd.DataFrame(cols)
    df.loc[5, "acc_x"] = np.nan
    with pytest.raises(InputError, match=r"at row 5 \(position in the DataFrame, from 0\)"):
        imulab.load(df)
    with pytest.raises(InputError, match="the DataFrame has no rows"):
        imulab.load(df.iloc[:0])
