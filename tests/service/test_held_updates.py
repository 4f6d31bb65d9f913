"""A sensor that holds its value between updates (a magnetometer slower than the IMU) keeps its
updates through storage: a dataset read back (after a restart, or evicted from the LRU) has the
same ``updates`` as the log stored, so its Allan deviation and its noise-model tuning use the
sensor's own updates, as right after the upload. The oracle is the log that was stored."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest
from storedata import make_log

from imulab.core.kalman import log_preset_base
from imulab.core.log import ImuLog
from imulab.service import store as store_module
from imulab.service.allan import allan_summary
from imulab.service.store import Store


def _held_log() -> ImuLog:
    log = make_log(24_000, rate=200.0)
    held = log.mag[(np.arange(log.n) // 4) * 4]  # 50 Hz updates in a 200 Hz log
    updates = {"mag": np.arange(0, log.n, 4)}
    return dataclasses.replace(log, mag=held, updates=updates)


def test_a_stored_log_is_read_back_with_its_updates(tmp_path: Path) -> None:
    log = _held_log()
    meta = Store(tmp_path).add_dataset(log, "held")
    back = Store(tmp_path).arrays(meta["id"]).log  # a fresh store: decoded from Parquet
    assert set(back.updates) == {"mag"}
    np.testing.assert_array_equal(back.updates["mag"], log.updates["mag"])
    np.testing.assert_array_equal(back.mag, log.mag)
    want = allan_summary(log)["sensors"]["mag"]
    got = allan_summary(back)["sensors"]["mag"]
    assert got["tau"] == want["tau"] and got["adev"] == want["adev"]
    for a, b in zip(
        log_preset_base(back, "mag", "noise-model"),
        log_preset_base(log, "mag", "noise-model"),
        strict=True,
    ):
        np.testing.assert_array_equal(a, b)


def test_logs_without_held_sensors_store_no_update_columns(tmp_path: Path) -> None:
    store = Store(tmp_path)
    meta = store.add_dataset(make_log(5000), "plain")
    row = store._dataset_row(meta["id"])
    names = pq.ParquetFile(tmp_path / row["file"]).schema_arrow.names
    assert not [n for n in names if n.startswith(store_module.UPDATES_PREFIX)]
    assert Store(tmp_path).arrays(meta["id"]).log.updates == {}


def test_a_file_stored_before_the_marks_gets_its_updates_found_again(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A dataset written without the update marks (as before them) is read back with the
    updates the loader's rule finds in its values: those of the stored log here."""
    log = _held_log()
    monkeypatch.setattr(store_module, "_dataset_columns", lambda lg: lg.to_columns(False))
    meta = Store(tmp_path).add_dataset(log, "old")
    monkeypatch.undo()
    names = pq.ParquetFile(
        tmp_path / Store(tmp_path)._dataset_row(meta["id"])["file"]
    ).schema_arrow.names
    assert not [n for n in names if n.startswith(store_module.UPDATES_PREFIX)]
    back = Store(tmp_path).arrays(meta["id"]).log
    np.testing.assert_array_equal(back.updates["mag"], log.updates["mag"])
    assert set(back.updates) == {"mag"}
