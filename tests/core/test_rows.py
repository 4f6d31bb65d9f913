"""Per-row reductions (imulab.core.rows) against numpy's axis=1 forms, their oracles."""

from __future__ import annotations

import numpy as np
import pytest

from imulab.core.rows import row_norms, rows_equal, rows_finite, rows_zero

TINY = np.nextafter(0.0, 1.0)  # the smallest subnormal
BIG = np.finfo(np.float64).max


def _awkward(k: int) -> np.ndarray:
    """Rows of k values with every case the reductions must get right, then noise."""
    special = [0.0, -0.0, TINY, -TINY, 1.0, BIG, -BIG, np.nan, np.inf, -np.inf, 1e-300, 1e300]
    rng = np.random.default_rng(k)
    rows = rng.choice(special, size=(4000, k))
    rows[::3] = 0.0
    rows[1::7, 0] = -0.0
    noise = rng.standard_normal((3000, k)) * 10.0 ** rng.integers(-5, 5, (3000, 1))
    return np.vstack([rows, noise])


@pytest.mark.parametrize("k", [1, 3, 4, 7])
def test_rows_finite_and_zero_equal_numpy_exactly(k: int) -> None:
    x = _awkward(k)
    np.testing.assert_array_equal(rows_finite(x), np.isfinite(x).all(axis=1))
    np.testing.assert_array_equal(rows_zero(x), np.all(x == 0.0, axis=1))


def test_a_finite_row_whose_sum_overflows_is_finite() -> None:
    x = np.array([[BIG, BIG, 1.0], [BIG, -BIG, 0.0], [np.inf, -np.inf, 0.0], [np.nan, 0.0, 0.0]])
    np.testing.assert_array_equal(rows_finite(x), [True, True, False, False])


def test_strided_views_and_empty_inputs() -> None:
    x = _awkward(6)
    view = x[::2, 1:5]  # neither C- nor F-contiguous
    np.testing.assert_array_equal(rows_finite(view), np.isfinite(view).all(axis=1))
    np.testing.assert_array_equal(rows_zero(view), np.all(view == 0.0, axis=1))
    assert rows_finite(np.empty((0, 3))).shape == (0,)
    assert rows_zero(np.empty((0, 4))).shape == (0,)
    assert row_norms(np.empty((0, 3))).shape == (0,)


@pytest.mark.parametrize("k", [3, 4])
def test_row_norms_within_two_ulps_of_numpy(k: int) -> None:
    rng = np.random.default_rng(1)
    x = rng.standard_normal((100_000, k)) * 10.0 ** rng.integers(-150, 150, (100_000, 1))
    ours, theirs = row_norms(x), np.linalg.norm(x, axis=1)
    assert np.all(np.abs(ours - theirs) <= 2 * np.spacing(theirs))


def test_row_norms_of_special_rows() -> None:
    x = np.array([[np.nan, 1.0, 0.0], [np.inf, 1.0, 0.0], [3.0, 4.0, 0.0], [0.0, -0.0, 0.0]])
    np.testing.assert_array_equal(row_norms(x), [np.nan, np.inf, 5.0, 0.0])


@pytest.mark.parametrize("k", [1, 3, 4])
def test_rows_equal_equals_numpy_exactly(k: int) -> None:
    x = _awkward(k)
    a, b = x[1:], x[:-1].copy()
    b[::5] = a[::5]  # repeats
    b[1::11, -1] = -a[1::11, -1]  # -0 against +0 where a holds zeros
    np.testing.assert_array_equal(rows_equal(a, b), np.all(a == b, axis=1))
    np.testing.assert_array_equal(rows_equal(a[::3], b[::3]), np.all(a[::3] == b[::3], axis=1))
