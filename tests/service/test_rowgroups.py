"""A dataset read back by row groups: the index range of a time range, the rows asked for, and
windows equal to those of its decoded log (today's path).

The oracle of each test is the window of the same request on a store whose LRU holds the
decoded log; the store under test is a fresh one on the same folder (as after a restart).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from storedata import Stored, make_log, store_log

from imulab.errors import InputError
from imulab.service.overview import Overview
from imulab.service.rowgroups import RowGroups
from imulab.service.store import ROW_GROUP_ROWS
from imulab.service.window import OVERVIEW_MIN_SAMPLES, time_range, window

CHANNELS = ["acc_x", "gyr_z", "mag_x", "mag_y"]
LONG_ROWS = 2 * ROW_GROUP_ROWS + 75_712  # 600,000: two full groups and a partial one


def _answer(store: Any, ds: str, t0: Any, t1: Any, points: int, run: str | None = None) -> dict:
    out = window(store, ds, CHANNELS + ["roll"], t0, t1, points, run)
    out.pop("server_ms")
    return out


@pytest.fixture()
def small(tmp_path) -> Iterator[Stored]:
    """5,500 samples in groups of 1,000 rows: five full groups and a partial one of 500."""
    stored = store_log(tmp_path / "data", make_log(5500), group_rows=1000)
    yield stored
    stored.hot.close()
    stored.cold.close()


@pytest.fixture(scope="module")
def long(tmp_path_factory) -> Iterator[Stored]:
    """600,000 samples (> OVERVIEW_MIN_SAMPLES) in the store's own groups; mag_x has a NaN."""
    log = make_log(LONG_ROWS, seed=3, nan_at=400_000)
    stored = store_log(tmp_path_factory.mktemp("long"), log)
    yield stored
    stored.hot.close()
    stored.cold.close()


RANGES = [
    (12.0, 12.5),  # inside one group
    (8.0, 31.0),  # across group boundaries
    (9.99, 10.0),  # ends exactly on a group's last and next group's first sample
    (-5.0, -1.0),  # before the first sample
    (60.0, 70.0),  # after the last sample
    (None, 7.0),  # open start
    (43.0, None),  # open end, into the last partial group
    (None, None),  # everything
    (30.0, 20.0),  # reversed: empty
]


@pytest.mark.parametrize("t0,t1", RANGES)
@pytest.mark.parametrize("points", [4, 500, 20000])
def test_window_by_row_groups_equals_the_decoded_window(small, no_decoding, t0, t1, points):
    want = _answer(small.hot, small.id, t0, t1, points)
    assert _answer(small.cold, small.id, t0, t1, points) == want
    assert f"d:{small.id}" not in small.cold._cache  # nothing decoded, nothing kept


@pytest.mark.parametrize("statistics", [True, False])
def test_time_range_equals_searchsorted_on_the_whole_t(small, reads, statistics) -> None:
    path = small.folder / "datasets" / f"{small.id}.parquet"
    if not statistics:  # as a file written before t had statistics (in groups of 700 rows)
        pq.write_table(pq.read_table(path), path, row_group_size=700, write_statistics=False)
    del reads[:]
    groups = RowGroups(path, small.cold.dataset(small.id))
    # the statistics give each group's last time; without them each group's t is read once
    assert reads == ([] if statistics else [(1, ("t",))] * 8)
    assert list(groups.starts) == list(range(0, 5500, 1000 if statistics else 700)) + [5500]
    t = small.log.t
    del reads[:]
    probes = [None, -1.0, 0.0, 9.99, 10.0, 10.005, 27.3, 54.99, 55.0, float("nan"), np.inf]
    for t0 in probes:
        for t1 in probes:
            assert groups.time_range(t0, t1) == time_range(t, t0, t1), (t0, t1)
    # each search reads the t of one group at most
    assert all(n == 1 and columns == ("t",) for n, columns in reads)
    assert len(reads) <= 2 * len(probes) ** 2
    for t0, t1 in RANGES:
        want = _answer(small.hot, small.id, t0, t1, 300)
        assert _answer(small.cold, small.id, t0, t1, 300) == want


def test_read_returns_the_rows_asked_for_from_their_groups_only(small, reads) -> None:
    groups = small.cold.row_groups(small.id)
    for start, stop in [(0, 1), (999, 1001), (2500, 2500), (1200, 5500), (5400, 9000), (-3, 2)]:
        del reads[:]
        span = groups.read(start, stop, ["gyr_z"])
        lo, hi = max(0, start), min(5500, stop)
        assert span.start == lo and span.stop == max(lo, hi)
        np.testing.assert_array_equal(span.t, small.log.t[lo:hi])
        np.testing.assert_array_equal(span.columns["gyr_z"], small.log.gyr[lo:hi, 2])
        overlapping = (hi - 1) // 1000 - lo // 1000 + 1 if hi > lo else 0
        assert reads == ([(overlapping, ("t", "gyr_z"))] if overlapping else [])
    i0, i1, span = groups.read_time(20.0, 20.5, ["acc_x"], margin=300)
    assert (i0, i1) == (2000, 2051) and (span.start, span.stop) == (1700, 2351)
    np.testing.assert_array_equal(span.columns["acc_x"], small.log.acc[1700:2351, 0])


def test_a_tiny_dataset_of_one_group(tmp_path, no_decoding) -> None:
    stored = store_log(tmp_path / "data", make_log(37, rate=10.0))
    try:
        assert len(stored.cold.row_groups(stored.id).starts) == 2
        for t0, t1 in [(None, None), (1.0, 2.0), (3.6, None), (5.0, 9.0)]:
            assert _answer(stored.cold, stored.id, t0, t1, 10) == _answer(
                stored.hot, stored.id, t0, t1, 10
            )
    finally:
        stored.hot.close()
        stored.cold.close()


def _assert_same_overview(got: Overview | None, want: Overview) -> None:
    """The same levels: bucket, indices, t and y, bit for bit and of the same dtypes."""
    assert got is not None
    for a, b in zip(got.levels, want.levels, strict=True):
        assert a[0] == b[0]
        for x, y in zip(a[1:], b[1:], strict=True):
            np.testing.assert_array_equal(x, y)
            assert x.dtype == y.dtype


def test_overview_stream_equals_the_whole_series_build() -> None:
    rng = np.random.default_rng(7)
    n = 70_001
    t, y = np.arange(n) / 50.0, rng.standard_normal(n)
    y[5000:5100] = 0.5  # ties: the first of equal extremes wins, as in argmin/argmax
    cuts = np.sort(rng.choice(np.arange(1, n), size=40, replace=False))
    cuts = np.concatenate([[0, 0], cuts[:20], cuts[20:21], cuts[20:], [n]])  # an empty chunk too
    chunks = [(t[a:b], y[a:b]) for a, b in zip(cuts[:-1], cuts[1:], strict=True)]
    _assert_same_overview(Overview.stream(chunks), Overview.build(t, y))
    y[n - 3] = np.nan
    assert Overview.stream([(t[:60_000], y[:60_000]), (t[60_000:], y[60_000:])]) is None


@pytest.mark.parametrize(
    "t0,t1,points",
    [(None, None, 2000), (None, None, 100), (100.0, 5900.0, 200), (2620.0, 2621.0, 2000)],
)
def test_a_long_channel_windowed_from_a_streamed_overview(
    long, no_decoding, reads, t0, t1, points
) -> None:
    assert long.log.n > OVERVIEW_MIN_SAMPLES
    want = _answer(long.hot, long.id, t0, t1, points)
    cold = long.fresh()
    del reads[:]
    assert _answer(cold, long.id, t0, t1, points) == want
    # one row group at a time: the overviews are streamed, no column is read whole (but the
    # NaN channel's: it has no overview, its window is decimated from its samples)
    assert reads and all(n == 1 for n, columns in reads if "mag_x" not in columns)
    groups = cold.row_groups(long.id)
    if (t0, t1) == (None, None):
        oracle = Overview.build(long.log.t, long.log.acc[:, 0])
        _assert_same_overview(groups.overviews["raw:acc_x"], oracle)
        assert groups.overviews["raw:mag_x"] is None  # NaN: no overview, as the decoded path
    assert f"d:{long.id}" not in cold._cache


def test_a_full_window_of_a_nan_channel_reads_only_that_column(long, no_decoding, reads) -> None:
    want = window(long.hot, long.id, ["mag_x"], None, None, 2000, None)
    cold = long.fresh()
    del reads[:]
    got = window(cold, long.id, ["mag_x"], None, None, 2000, None)
    assert got["channels"] == want["channels"]
    assert {columns for _, columns in reads} <= {("t",), ("t", "mag_x")}


def test_a_run_windowed_over_an_evicted_dataset(long, no_decoding) -> None:
    """The run's columns come from the run; its overviews are streamed over the dataset's t."""
    rng = np.random.default_rng(1)
    n = long.log.n
    roll = np.cumsum(rng.standard_normal(n)) * 1e-3
    reference = roll + 0.01
    reference[1000:2000] = np.nan  # the reference lost: NaN, no overview
    cols = {
        "acc_x": long.log.acc[:, 0] * 0.5,
        "gyr_z": long.log.gyr[:, 2] * 0.5,
        "roll_raw": roll,
        "roll_filtered": roll * 0.9,
        "roll_reference": reference,
    }
    run_id = long.hot.add_run(long.id, {}, None)
    long.hot.finish_run(run_id, pa.table(cols), {}, {})
    for t0, t1, points in [(None, None, 2000), (None, None, 20000), (3000.0, 3030.0, 500)]:
        want = _answer(long.hot, long.id, t0, t1, points, run_id)
        assert _answer(long.fresh(), long.id, t0, t1, points, run_id) == want
        assert set(want["channels"]["roll"]) == {"raw", "filtered", "reference"}


def test_bad_requests_and_a_deleted_dataset(small) -> None:
    with pytest.raises(InputError, match="unknown channel 'acc_q'"):
        window(small.cold, small.id, ["acc_q"], None, None, 100, None)
    small.cold.row_groups(small.id)
    assert small.id in small.cold._readers
    small.cold.delete_dataset(small.id)
    assert small.id not in small.cold._readers
    with pytest.raises(InputError) as err:
        window(small.cold, small.id, ["acc_x"], None, None, 100, None)
    assert err.value.status_code == 404
