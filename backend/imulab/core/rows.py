"""Per-row reductions of narrow (n, k) arrays (a sensor's x, y, z; a quaternion's w, x, y, z).

numpy reduces ``axis=1`` of a C-contiguous (n, 3) or (n, 4) array one short row at a time, 3 to
10 times slower than the same reduction as a product over the rows: on 1 M rows x 4,
``np.linalg.norm(q, axis=1)`` takes 39 ms, :func:`row_norms` 12 ms; ``np.isfinite(q).all(axis=1)``
22 ms, :func:`rows_finite` 3 ms. The whole-log checks of an upload (a 5 M-row log with a
reference quaternion) run these over every row.
"""

from __future__ import annotations

import numpy as np


def row_norms(x: np.ndarray) -> np.ndarray:
    """Euclidean norm of each row of x (n, k) float64 -> (n,) float64.

    The sum of squares of a row in one ``einsum`` (within an ulp or two of
    ``np.linalg.norm(x, axis=1)``: its additions may be grouped differently); NaN where the row
    holds a NaN, inf where it holds an inf and no NaN.
    """
    x = np.asarray(x, dtype=np.float64)
    return np.sqrt(np.einsum("ij,ij->i", x, x))


def rows_finite(x: np.ndarray) -> np.ndarray:
    """(n,) bool: every value of the row of x (n, k) float64 is finite.

    A row's sum (a matrix-vector product) is finite when all its values are, NaN or inf when one
    is not; a sum that overflows with finite values only is checked again value by value, so
    the answer is exactly ``np.isfinite(x).all(axis=1)``.
    """
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):  # NaN, inf and overflow are the point
        ok = np.isfinite(x @ np.ones(x.shape[1]))
    doubt = np.flatnonzero(~ok)
    if doubt.size:
        ok[doubt] = np.isfinite(x[doubt]).all(axis=1)
    return ok


def rows_zero(x: np.ndarray) -> np.ndarray:
    """(n,) bool: every value of the row of x (n, k) float64 is zero (+0 or -0).

    The sum of a row's magnitudes is zero exactly when each is (a nonzero magnitude, even the
    smallest subnormal, keeps the sum above zero; NaN keeps it from equalling zero): exactly
    ``np.all(x == 0, axis=1)``.
    """
    x = np.asarray(x, dtype=np.float64)
    with np.errstate(over="ignore", invalid="ignore"):
        return np.asarray((np.abs(x) @ np.ones(x.shape[1])) == 0.0)


def rows_equal(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """(n,) bool: row i of a (n, k) equals row i of b (n, k) in every column (``==``: NaN never
    equals, -0 equals +0), exactly ``np.all(a == b, axis=1)``, a column at a time."""
    same = a[:, 0] == b[:, 0]
    for j in range(1, a.shape[1]):
        same &= a[:, j] == b[:, j]
    return np.asarray(same)
