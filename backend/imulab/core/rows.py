"""Per-row reductions of narrow (n, k) arrays (a sensor's x, y, z; a quaternion's w, x, y, z).

numpy reduces ``axis=1`` of a C-contiguous (n, 3) or (n, 4) array one short row at a time, 3 to
10 times slower than the same reduction done otherwise: on 1 M rows x 4,
``np.linalg.norm(q, axis=1)`` takes 39 ms, :func:`row_norms` (one einsum) 12 ms;
``np.isfinite(q).all(axis=1)`` 22 ms, :func:`rows_finite` (a column at a time) 6 ms, whatever
the values. The whole-log checks of an upload (a 5 M-row log with a reference quaternion) run
these over every row.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def row_norms(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of x (n, k) float64 -> (n,) float64.

    The sum of squares of a row in one ``einsum`` (within an ulp or two of
    ``np.linalg.norm(x, axis=1)``: its additions may be grouped differently); NaN where the row
    holds a NaN, inf where it holds an inf and no NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    return np.sqrt(np.einsum("ij,ij->i", x, x))


def _every_column(x: np.ndarray, holds: Callable[[np.ndarray], np.ndarray]) -> np.ndarray:
    """(n,) bool: ``holds`` (a column (n,) -> (n,) bool) is true in every column of x (n, k),
    combined a column at a time (exact, and the same speed whatever the values)."""
    ok = np.ones(x.shape[0], dtype=bool)
    for j in range(x.shape[1]):
        ok &= holds(x[:, j])
    return ok


def rows_finite(x: np.ndarray) -> np.ndarray:
    """(n,) bool: every value of the row of x (n, k) is finite, exactly
    ``np.isfinite(x).all(axis=1)``."""
    return _every_column(np.asarray(x), np.isfinite)


def rows_zero(x: np.ndarray) -> np.ndarray:
    """(n,) bool: every value of the row of x (n, k) is zero (+0 or -0; NaN is not), exactly
    ``np.all(x == 0, axis=1)``."""
    return _every_column(np.asarray(x), lambda column: column == 0.0)


def rows_equal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) bool: row i of a (n, k) equals row i of b (n, k) in every column (``==``: NaN never
    equals, -0 equals +0), exactly ``np.all(a == b, axis=1)``, a column at a time."""
    same = np.ones(a.shape[0], dtype=bool)
    for j in range(a.shape[1]):
        same &= a[:, j] == b[:, j]
    return same
