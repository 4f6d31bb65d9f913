"""The preview of a dataset read by row groups equals the preview of its decoded log.

The oracle is the same request on a store whose LRU holds the decoded log (today's path); the
store under test is a fresh one on the same folder (as after a restart).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from storedata import Stored, make_log, store_log

from imulab.service import store as store_module
from imulab.service.preview import MAX_MARGIN, TuningCache, preview
from imulab.service.store import Store

ROWS, GROUP = 900_000, 50_000  # 18 groups: a window and its margins read about half of them

REQUESTS = [
    {"preset": "thesis"},
    {"preset": "noise-model", "sensors": {"acc": {"preset": "thesis"}}},
    {"preset": "thesis", "smooth": True, "sensors": {"acc": {"cutoff_hz": 2.0}}},
    # a cutoff this low settles over the longest margin, MAX_MARGIN samples on each side
    {"preset": "thesis", "smooth": True, "sensors": {"acc": {"cutoff_hz": 0.0005}}},
]
WINDOWS = [
    (4495.0, 4505.0),  # the middle: margins on both sides within the log
    (None, 3.0),  # the start: the margin before is cut at the first sample
    (8990.0, None),  # the end: the smoother's margin after is cut at the last
    (2499.0, 2501.0),  # across a group boundary (row 250,000)
    (1e6, None),  # after the last sample: empty
]


@pytest.fixture(scope="module")
def stored(tmp_path_factory) -> Iterator[Stored]:
    stored = store_log(tmp_path_factory.mktemp("preview"), make_log(ROWS, seed=4), GROUP)
    yield stored
    stored.hot.close()
    stored.cold.close()


@pytest.fixture(scope="module")
def tunings(stored) -> TuningCache:
    """The presets' base tunings of the dataset, computed once on the decoded log."""
    cache = TuningCache()
    for request in REQUESTS:
        _preview(stored.hot, cache, stored.id, request, (10.0, 20.0))
    return cache


def _preview(store: Store, cache: TuningCache, ds: str, request: dict, window: tuple) -> dict:
    body = {**request, "t0": window[0], "t1": window[1], "points": 20000}
    out = preview(store, cache, ds, {**body, "channels": ["acc_x", "acc_z", "gyr_y"]})
    out.pop("server_ms")
    return out


@pytest.mark.parametrize("window", WINDOWS)
@pytest.mark.parametrize("request_body", REQUESTS)
def test_preview_with_a_cached_base_reads_only_the_window_and_its_margins(
    stored, tunings, no_decoding, reads, request_body, window
) -> None:
    want = _preview(stored.hot, tunings, stored.id, request_body, window)
    cold = stored.fresh()
    del reads[:]
    assert _preview(cold, tunings, stored.id, request_body, window) == want
    if want["samples"]:
        assert want["channels"]["acc_x"]["filtered"]["t"]
        margin = want["sensors"]["acc"]["margin_samples"]
        assert margin == 0 if window[0] is None else 0 < margin <= MAX_MARGIN
    # the window's rows and MAX_MARGIN on each side: about half of the 18 groups, not all
    groups_read = sum(n for n, columns in reads if "acc_x" in columns)
    assert 0 < groups_read <= (2 * MAX_MARGIN + 1000) // GROUP + 2
    assert all(
        set(c) <= {"t", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"} for _, c in reads
    )
    assert f"d:{stored.id}" not in cold._cache


def test_preview_without_a_cached_base_reads_the_tuned_sensors_only(stored, monkeypatch) -> None:
    """The presets' own tuning characterizes every sample of a sensor: a miss reads that
    sensor's columns (and t) whole, once per (preset, sensor), not the rest of the dataset,
    and keeps no decoded log."""
    want = _preview(stored.hot, TuningCache(), stored.id, REQUESTS[1], WINDOWS[0])
    cold, cache = stored.fresh(), TuningCache()
    read: list[str] = []
    column = store_module.ParquetColumns.__getitem__

    def counted(self: Any, name: str) -> Any:
        read.append(name)
        return column(self, name)

    monkeypatch.setattr(store_module.ParquetColumns, "__getitem__", counted)
    assert _preview(cold, cache, stored.id, REQUESTS[1], WINDOWS[0]) == want
    # acc (thesis) and gyr (noise-model) tuned: their columns and t, once each; no mag
    assert sorted(read) == sorted(["t", "acc_x", "acc_y", "acc_z", "t", "gyr_x", "gyr_y", "gyr_z"])
    assert f"d:{stored.id}" not in cold._cache
    again = _preview(cold, cache, stored.id, REQUESTS[1], WINDOWS[3])
    assert again == _preview(stored.hot, cache, stored.id, REQUESTS[1], WINDOWS[3])
    assert len(read) == 8  # the bases are cached: the next preview reads row groups only
