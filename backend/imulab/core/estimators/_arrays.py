"""Small array helper the estimator modules share."""

from __future__ import annotations

import numpy as np


def c64(a: np.ndarray | None) -> np.ndarray:
    """``a`` as a C-contiguous float64 array (the C core and the packages want that)."""
    return np.ascontiguousarray(a, dtype=np.float64)
