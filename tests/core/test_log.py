"""ImuLog.to_columns / from_columns: the one conversion between a log and flat columns."""

from __future__ import annotations

import numpy as np
import pytest

from imulab.core.log import AXES, QUAT, ImuLog, channel_names
from imulab.errors import InputError


def _log(with_mag: bool = True, with_ref: bool = True) -> ImuLog:
    rng = np.random.default_rng(3)
    n = 50
    q = rng.normal(size=(n, 4))
    return ImuLog(
        t=np.arange(n) / 100.0,
        acc=rng.normal(size=(n, 3)),
        gyr=rng.normal(size=(n, 3)),
        mag=rng.normal(size=(n, 3)) if with_mag else None,
        q_ref=q / np.linalg.norm(q, axis=1, keepdims=True) if with_ref else None,
        rate=100.0,
        movement=rng.random(n) > 0.5,
        units={"acc": "g"},
        source="x.csv",
    )


def test_columns_hold_each_axis_of_each_channel() -> None:
    log = _log()
    cols = log.to_columns()
    assert list(cols) == ["t", *channel_names(), *QUAT, "movement"]
    for sensor in ("acc", "gyr", "mag"):
        for i, axis in enumerate(AXES):
            np.testing.assert_array_equal(cols[f"{sensor}_{axis}"], log.sensor(sensor)[:, i])
    np.testing.assert_array_equal(cols["qz"], log.q_ref[:, 3])
    assert cols["movement"].dtype == np.uint8
    assert all(c.flags.c_contiguous for c in cols.values())


@pytest.mark.parametrize("with_mag,with_ref", [(True, True), (False, False)])
def test_round_trip_is_exact(with_mag: bool, with_ref: bool) -> None:
    log = _log(with_mag, with_ref)
    back = ImuLog.from_columns(log.to_columns(), log.rate, units=log.units, source=log.source)
    for name in ("t", "acc", "gyr", "mag", "q_ref", "movement"):
        a, b = getattr(log, name), getattr(back, name)
        assert (a is None) == (b is None), name
        if a is not None:
            np.testing.assert_array_equal(a, b)
    assert back.units == log.units and back.source == "x.csv" and back.rate == 100.0


def test_incomplete_triad_is_named() -> None:
    cols = _log().to_columns()
    del cols["gyr_y"]
    with pytest.raises(InputError, match="gyr_y"):
        ImuLog.from_columns(cols, 100.0)
