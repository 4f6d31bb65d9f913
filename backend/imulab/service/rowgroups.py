"""Reading a stored dataset back a row group at a time, without decoding it whole.

A dataset's Parquet file (service/store.py) holds its columns in row groups of
``ROW_GROUP_ROWS`` rows, with min/max statistics of ``t``. :class:`RowGroups` finds the index
range of a time range from those statistics and the ``t`` of at most two groups, and reads the
columns a request needs over the groups that hold its rows (memory-mapped), or streams a column
group by group. What it keeps per dataset is small: each group's first row and last time, and
the ``overviews`` the window endpoint caches in it (service/window.py).
"""

from __future__ import annotations

import threading
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import numpy as np
import pyarrow.parquet as pq

from imulab.errors import InputError


@dataclass(frozen=True)
class Span:
    """Consecutive rows ``start .. start + len(t)`` of a dataset.

    Attributes:
        start: global index of the first row (0 = the dataset's first sample).
        t: (m,) seconds.
        columns: the columns read, each (m,) (float64; ``movement`` uint8).
    """

    start: int
    t: np.ndarray
    columns: dict[str, np.ndarray]

    @property
    def stop(self) -> int:
        """Global index one past the last row."""
        return self.start + int(self.t.shape[0])


class RowGroups:
    """The row groups of one dataset's Parquet file: their layout, time bounds and reads.

    ``meta`` is the dataset's catalog metadata (rate, channels, sensors, ...). ``overviews``
    caches the min/max overviews of long channels built by streaming (the window endpoint fills
    it under ``lock``). Each read opens the file anew (memory-mapped), so concurrent requests
    share nothing but the layout.
    """

    def __init__(self, path: Path, meta: dict[str, Any]) -> None:
        self.path = Path(path)
        self.meta = meta
        self.overviews: dict[str, Any] = {}
        self.lock = threading.Lock()
        self._metadata: pq.FileMetaData | None = None
        pf = self._open()
        self.names: tuple[str, ...] = tuple(pf.schema_arrow.names)
        self._metadata = md = pf.metadata
        self._ids = [k for k in range(md.num_row_groups) if md.row_group(k).num_rows > 0]
        rows = [md.row_group(k).num_rows for k in self._ids]
        self.starts = np.concatenate([[0], np.cumsum(rows, dtype=np.int64)]).astype(np.int64)
        """(g + 1,) global index of each non-empty group's first row, then the row count."""
        self.t_last = self._t_last(pf)
        """(g,) seconds: the last (largest) time of each group."""

    @property
    def n(self) -> int:
        """Rows in the file."""
        return int(self.starts[-1])

    # ------------------------------------------------------------------ layout
    def _open(self) -> pq.ParquetFile:
        """The file, memory-mapped (its footer parsed once, at the first open)."""
        try:
            return pq.ParquetFile(self.path, memory_map=True, metadata=self._metadata)
        except FileNotFoundError:
            raise InputError(f"dataset {self.meta['id']!r} was deleted", 410) from None

    def _t_last(self, pf: pq.ParquetFile) -> np.ndarray:
        """Each group's last time: its ``t`` maximum from the statistics when every group has
        them and they do not decrease from group to group; else read from each group's ``t``
        (one group at a time: a file written without statistics)."""
        column = self.names.index("t")
        lows, highs = [], []
        for k in self._ids:
            stats = pf.metadata.row_group(k).column(column).statistics
            if stats is None or not stats.has_min_max:
                return self._t_last_read()
            lows.append(float(stats.min))
            highs.append(float(stats.max))
        lo, hi = np.asarray(lows), np.asarray(highs)
        if not (np.all(lo <= hi) and np.all(hi[:-1] <= lo[1:])):
            return self._t_last_read()
        return hi

    def _t_last_read(self) -> np.ndarray:
        last = [self._group_t(self._open(), j)[-1] for j in range(len(self._ids))]
        return np.asarray(last, dtype=np.float64)

    def _group_t(self, pf: pq.ParquetFile, j: int) -> np.ndarray:
        """(rows of group j,) seconds: the ``t`` of the j-th non-empty group."""
        return _column(pf.read_row_group(self._ids[j], columns=["t"]), "t")

    # ------------------------------------------------------------------ time to rows
    def time_range(self, t0: float | None, t1: float | None) -> tuple[int, int]:
        """The half-open global index range of the samples with t0 <= t <= t1 (None: open end),
        equal to ``service.window.time_range`` on the whole ``t``; reads the ``t`` of at most
        the two groups holding the range's ends."""
        pf = self._open()
        i0 = 0 if t0 is None else self._search(pf, t0, "left")
        i1 = self.n if t1 is None else self._search(pf, t1, "right")
        return i0, max(i0, i1)

    def _search(self, pf: pq.ParquetFile, value: float, side: Literal["left", "right"]) -> int:
        """``np.searchsorted(t, value, side)`` over the whole (increasing) t: the groups before
        the one holding the answer end before ``value``, so only that group's t is read."""
        j = int(np.searchsorted(self.t_last, value, side=side))
        if j == len(self._ids):
            return self.n
        return int(self.starts[j]) + int(np.searchsorted(self._group_t(pf, j), value, side=side))

    # ------------------------------------------------------------------ reads
    def read(self, start: int, stop: int, columns: Sequence[str]) -> Span:
        """Rows ``start .. stop - 1`` (clipped to the file) of ``t`` and ``columns``, read from
        the groups that hold them only."""
        start, stop = max(0, int(start)), min(self.n, int(stop))
        names = ["t", *(c for c in columns if c != "t")]
        if stop <= start:
            return Span(min(start, self.n), np.empty(0), {c: np.empty(0) for c in names})
        j0 = int(np.searchsorted(self.starts, start, side="right")) - 1
        j1 = int(np.searchsorted(self.starts, stop, side="left"))
        table = self._open().read_row_groups(self._ids[j0:j1], columns=names, use_threads=False)
        cut = slice(start - int(self.starts[j0]), stop - int(self.starts[j0]))
        cols = {c: _column(table, c)[cut] for c in names}
        return Span(start, cols.pop("t"), cols)

    def read_time(
        self, t0: float | None, t1: float | None, columns: Sequence[str], margin: int = 0
    ) -> tuple[int, int, Span]:
        """The samples of [t0, t1] (None: open end) with ``margin`` rows more on each side
        (clipped to the file), e.g. a filter's warm-up: (i0, i1, span), i0 .. i1 - 1 the global
        indices of the range's samples, ``span`` the rows read (span.start <= i0 <= i1 <=
        span.stop)."""
        i0, i1 = self.time_range(t0, t1)
        return i0, i1, self.read(i0 - margin, i1 + margin, columns)

    def t_at(self, index: int) -> float:
        """The time in seconds of the sample at global ``index`` (reads one group's t)."""
        return float(self.read(index, index + 1, []).t[0])

    def chunks(self, columns: Sequence[str]) -> Iterator[Span]:
        """Every row of ``t`` and ``columns``, one row group per span, in order: a caller that
        drops each span holds one group at a time (the file is mapped anew for each group, so
        the pages of the groups already read are unmapped, not held)."""
        names = ["t", *(c for c in columns if c != "t")]
        for j, k in enumerate(self._ids):
            table = self._open().read_row_group(k, columns=names, use_threads=False)
            cols = {c: _column(table, c) for c in names}
            yield Span(int(self.starts[j]), cols.pop("t"), cols)


def _column(table: Any, name: str) -> np.ndarray:
    """One column of a pyarrow table as an (m,) numpy array (no copy when it is one chunk)."""
    return np.asarray(table.column(name).to_numpy())
