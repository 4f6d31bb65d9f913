"""A dataset's row groups read back: the index range of a time range, and the rows asked for."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pyarrow.parquet as pq
import pytest
from storedata import Stored, make_log, store_log

from imulab.service.rowgroups import RowGroups
from imulab.service.window import time_range


@pytest.fixture()
def small(tmp_path) -> Iterator[Stored]:
    """5,500 samples in groups of 1,000 rows: five full groups and a partial one of 500."""
    stored = store_log(tmp_path / "data", make_log(5500), group_rows=1000)
    yield stored
    stored.hot.close()
    stored.cold.close()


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
