"""Min/max overview levels of a long series: the index of the min and of the max of every
bucket of 64 or 1,024 samples, in time order, built from the samples whole
(:meth:`Overview.build`) or streamed chunk by chunk (:meth:`Overview.stream`); the window
endpoint (service/window.py) decimates them instead of the raw samples when a window spans many
buckets per output point."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass

import numpy as np

OVERVIEW_BUCKETS = (1024, 64)
"""Samples per bucket of the min/max overview levels, coarsest first (2 points per bucket)."""


@dataclass(frozen=True)
class Overview:
    """Min/max overview levels of one series: (bucket, indices, t, y) per level, coarsest first."""

    levels: tuple[tuple[int, np.ndarray, np.ndarray, np.ndarray], ...]

    @classmethod
    def build(cls, t: np.ndarray, y: np.ndarray) -> Overview:
        """The levels of t, y (n,): the finest from the samples, each coarser one from the
        extremes of the finer (a bucket of 1,024 is 16 of 64: the same indices, read from
        1/32 of the samples)."""
        levels = []
        finer: tuple[int, np.ndarray, np.ndarray] | None = None
        for bucket in sorted(OVERVIEW_BUCKETS):
            lo, hi = _bucket_extremes(y, bucket, finer)
            idx = _merged(lo, hi, y, bucket)
            levels.append((bucket, idx, np.ascontiguousarray(t[idx]), np.ascontiguousarray(y[idx])))
            finer = (bucket, lo, hi)
        return cls(tuple(sorted(levels, key=lambda level: -level[0])))

    @classmethod
    def stream(cls, chunks: Iterable[tuple[np.ndarray, np.ndarray]]) -> Overview | None:
        """:meth:`build` of a series given as consecutive (t, y) chunks, (m,) each of any
        length, holding one chunk at a time: the same indices, t and y. None when a value is
        NaN (such a series gets no overview)."""
        levels = [_LevelStream(bucket) for bucket in OVERVIEW_BUCKETS]
        for t, y in chunks:
            if np.isnan(y).any():
                return None
            for level in levels:
                level.add(t, y)
        return cls(tuple(level.finish() for level in levels))


class _LevelStream:
    """One overview level built chunk by chunk: :func:`overview_indices` of the whole series
    (the min and the max of every ``bucket`` samples from the first, the last bucket's tail,
    the first and the last sample) with their t and y. A bucket cut by a chunk's end is
    completed by the next chunk."""

    def __init__(self, bucket: int) -> None:
        self.bucket = bucket
        self.n = 0
        self.rest_t = self.rest_y = np.empty(0)
        self.last = (np.empty(0), np.empty(0))
        self.parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []

    def add(self, t: np.ndarray, y: np.ndarray) -> None:
        if not y.shape[0]:
            return
        if self.n == 0:
            self._keep(np.zeros(1, dtype=np.int64), t[:1], y[:1])
        start = self.n - self.rest_y.shape[0]  # global index of the unfinished bucket
        if self.rest_y.shape[0]:
            t, y = np.concatenate([self.rest_t, t]), np.concatenate([self.rest_y, y])
        self.n = start + y.shape[0]
        full = (y.shape[0] // self.bucket) * self.bucket
        local = _in_order(*_bucket_extremes(y, self.bucket, None))
        self._keep(start + local, t[local], y[local])
        self.rest_t, self.rest_y = t[full:].copy(), y[full:].copy()
        self.last = (t[-1:].copy(), y[-1:].copy())

    def _keep(self, idx: np.ndarray, t: np.ndarray, y: np.ndarray) -> None:
        self.parts.append((idx, np.array(t, dtype=np.float64), np.array(y, dtype=np.float64)))

    def finish(self) -> tuple[int, np.ndarray, np.ndarray, np.ndarray]:
        """(bucket, indices, t, y), as :meth:`Overview.build` gives them."""
        tail = self.rest_y.shape[0]
        if tail:
            local = _tail_pair(self.rest_y)
            self._keep(self.n - tail + local, self.rest_t[local], self.rest_y[local])
        if self.n:
            self._keep(np.array([self.n - 1], dtype=np.int64), *self.last)
        idx = np.concatenate([p[0] for p in self.parts])  # in order: build's, repeats and all
        first = _first_of_runs(idx)
        t = np.concatenate([p[1] for p in self.parts])[first]
        y = np.concatenate([p[2] for p in self.parts])[first]
        idx = idx[first]
        return self.bucket, idx, t, y


def overview_indices(y: np.ndarray, bucket: int) -> np.ndarray:
    """Indices of the min and the max of every ``bucket`` consecutive samples, ascending.

    Parameters
    ----------
    y : (n,) float64 series (NaN-free).
    bucket : samples per bucket.

    Returns
    -------
    (m,) int64 indices into ``y``, sorted, unique, first and last sample included: the same
    as ``np.unique`` of them all (the buckets are in order, so no sort is needed).
    """
    lo, hi = _bucket_extremes(y, bucket, None)
    return _merged(lo, hi, y, bucket)


def _bucket_extremes(
    y: np.ndarray, bucket: int, finer: tuple[int, np.ndarray, np.ndarray] | None
) -> tuple[np.ndarray, np.ndarray]:
    """(argmin, argmax) (n // bucket,) int64 of every whole bucket of y (n,), the first of
    equal values as np.argmin / np.argmax; from a finer level's (fine bucket, argmin, argmax)
    when the bucket is a multiple of it (the first finer bucket holding the extreme, then its
    first index holding it: the same index)."""
    count = y.shape[0] // bucket
    if finer is not None and bucket % finer[0] == 0:
        k = bucket // finer[0]
        lo_f = finer[1][: count * k].reshape(count, k)
        hi_f = finer[2][: count * k].reshape(count, k)
        rows = np.arange(count)
        lo = lo_f[rows, y[lo_f].argmin(axis=1)]
        hi = hi_f[rows, y[hi_f].argmax(axis=1)]
        return lo, hi
    if y.strides[0] != y.itemsize:  # a column of a sensor's (n, 3): read in contiguous pieces
        return _piecewise_extremes(y, bucket, count)
    blocks = y[: count * bucket].reshape(count, bucket)
    base = np.arange(count, dtype=np.int64) * bucket
    return base + blocks.argmin(axis=1), base + blocks.argmax(axis=1)


#: Buckets of a strided series copied at a time by :func:`_piecewise_extremes` (with buckets of
#: 64 samples, 1 M samples: 8 MB).
PIECE_BUCKETS = 1 << 14


def _piecewise_extremes(y: np.ndarray, bucket: int, count: int) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_bucket_extremes` of the ``count`` whole buckets of a strided y (n,), each piece of
    ``PIECE_BUCKETS`` buckets copied contiguous first: numpy's row-wise argmin / argmax of
    strided rows is ~1.6x slower than the copy and the contiguous ones together (5 M samples, a
    column of (n, 3): 40 ms against 25 ms), and a piece at a time bounds the copy."""
    lo, hi = np.empty(count, dtype=np.int64), np.empty(count, dtype=np.int64)
    piece = np.empty(min(count, PIECE_BUCKETS) * bucket)
    for b0 in range(0, count, PIECE_BUCKETS):
        b1 = min(count, b0 + PIECE_BUCKETS)
        flat = piece[: (b1 - b0) * bucket]
        flat[:] = y[b0 * bucket : b1 * bucket]
        blocks = flat.reshape(b1 - b0, bucket)
        base = np.arange(b0, b1, dtype=np.int64) * bucket
        lo[b0:b1] = base + blocks.argmin(axis=1)
        hi[b0:b1] = base + blocks.argmax(axis=1)
    return lo, hi


def _merged(lo: np.ndarray, hi: np.ndarray, y: np.ndarray, bucket: int) -> np.ndarray:
    """The sorted unique indices of the first sample, each whole bucket's argmin and argmax
    (lo, hi), the tail's and the last sample of y (n,)."""
    n = y.shape[0]
    full = lo.shape[0] * bucket
    parts = [np.zeros(1, dtype=np.int64), _in_order(lo, hi)]
    if full < n:
        parts.append(full + _tail_pair(y[full:]))
    parts.append(np.array([n - 1], dtype=np.int64))
    idx = np.concatenate(parts)
    return idx[_first_of_runs(idx)]


def _in_order(lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(2 m,) int64: every bucket's argmin and argmax (lo, hi (m,)) in ascending order, bucket
    after bucket: sorted, since the buckets are disjoint and in order."""
    pairs = np.empty((lo.shape[0], 2), dtype=np.int64)
    np.minimum(lo, hi, out=pairs[:, 0])
    np.maximum(lo, hi, out=pairs[:, 1])
    return pairs.ravel()


def _tail_pair(tail: np.ndarray) -> np.ndarray:
    """The argmin and argmax (2,) int64 of the samples after the last whole bucket, ascending."""
    return np.sort(np.array([int(tail.argmin()), int(tail.argmax())], dtype=np.int64))


def _first_of_runs(idx: np.ndarray) -> np.ndarray:
    """(m,) bool: where the sorted indices idx (m,) differ from the one before (np.unique of a
    sorted array, its first occurrences)."""
    keep = np.ones(idx.shape[0], dtype=bool)
    np.not_equal(idx[1:], idx[:-1], out=keep[1:])
    return keep
