"""The min/max overview levels against their textbook form: np.unique of every bucket's argmin
and argmax, the tail's and the first and last sample (the levels are built without a sort, the
coarse one from the fine one's extremes), whole or streamed chunk by chunk."""

from __future__ import annotations

import numpy as np
import pytest

from imulab.service.overview import OVERVIEW_BUCKETS, Overview, overview_indices


def _oracle(y: np.ndarray, bucket: int) -> np.ndarray:
    n = y.shape[0]
    full = (n // bucket) * bucket
    blocks = y[:full].reshape(-1, bucket)
    base = np.arange(blocks.shape[0]) * bucket
    parts = [base + blocks.argmin(axis=1), base + blocks.argmax(axis=1), np.array([0, n - 1])]
    if full < n:
        tail = y[full:]
        parts.append(np.array([full + int(tail.argmin()), full + int(tail.argmax())]))
    return np.unique(np.concatenate(parts))


@pytest.mark.parametrize("n", [1, 2, 63, 64, 65, 1023, 1024, 1025, 5000, 70_001])
@pytest.mark.parametrize("kind", ["noise", "ties", "constant"])
def test_levels_are_the_unique_bucket_extremes(n: int, kind: str) -> None:
    rng = np.random.default_rng(n)
    values = {
        "noise": rng.standard_normal(n),
        "ties": np.round(rng.standard_normal(n)),  # equal values: the first one is kept
        "constant": np.zeros(n),
    }[kind]
    y = np.column_stack([values, values, values])[:, 1]  # a strided column, as the log's
    t = np.arange(n) * 0.01
    levels = Overview.build(t, y).levels
    assert [level[0] for level in levels] == list(OVERVIEW_BUCKETS)
    for bucket, idx, tt, yy in levels:
        want = _oracle(values, bucket)
        np.testing.assert_array_equal(idx, want)
        np.testing.assert_array_equal(overview_indices(y, bucket), want)
        np.testing.assert_array_equal(tt, t[want])
        np.testing.assert_array_equal(yy, values[want])
    for chunk in (50, 777):  # streamed: buckets cut by chunk ends, chunks below a bucket
        streamed = Overview.stream((t[i : i + chunk], y[i : i + chunk]) for i in range(0, n, chunk))
        assert streamed is not None
        for got, want_level in zip(streamed.levels, levels, strict=True):
            assert got[0] == want_level[0]
            for a, b in zip(got[1:], want_level[1:], strict=True):
                np.testing.assert_array_equal(a, b)


@pytest.mark.parametrize("pieces", [1, 3, 7])
def test_a_strided_series_read_in_pieces_gives_the_same_levels(
    monkeypatch: pytest.MonkeyPatch, pieces: int
) -> None:
    """A column of a sensor's (n, 3) array is copied a piece of PIECE_BUCKETS buckets at a
    time (the last piece partial): the same levels as the contiguous series."""
    from imulab.service import overview

    monkeypatch.setattr(overview, "PIECE_BUCKETS", pieces)
    rng = np.random.default_rng(pieces)
    values = np.round(rng.standard_normal(70_001) * 3)  # ties across piece edges
    strided = np.column_stack([values, values, values])[:, 2]
    t = np.arange(values.shape[0]) * 0.01
    for a, b in zip(
        Overview.build(t, strided).levels, Overview.build(t, values).levels, strict=True
    ):
        assert a[0] == b[0]
        for x, y in zip(a[1:], b[1:], strict=True):
            np.testing.assert_array_equal(x, y)
        np.testing.assert_array_equal(a[1], _oracle(values, a[0]))
