"""Argument checks shared by the Kalman filter modules, and the cancellation signal."""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import Any

import numpy as np

from imulab.errors import InputError

MODELS = ("random-walk", "constant-velocity")
#: Most columns one filter call takes (IMU_KF_MAX_AXES in csrc/include/imucore/kf.h).
MAX_AXES = 16

ProgressCallback = Callable[[float], Any]


class Cancelled(Exception):  # noqa: N818 (the name says what happened, like KeyboardInterrupt)
    """The ``progress`` callback returned False: the computation stopped early."""


def _samples_2d(samples: Any, name: str = "samples", check_finite: bool = True) -> np.ndarray:
    """(n, k) float64 C-contiguous copy-free view when possible; (n,) becomes (n, 1).

    ``check_finite=False`` leaves the NaN check to the C filter (it detects any non-finite
    sample at no cost; :func:`_nonfinite_error` then locates it for the message)."""
    arr = np.asarray(samples)
    if arr.dtype.kind not in "fiu":
        raise InputError(f"{name}: expected real numbers, got dtype {arr.dtype}")
    if arr.ndim == 1:
        arr = arr[:, None]
    if arr.ndim != 2:
        raise InputError(f"{name}: expected shape (n, k), got {arr.shape}")
    n, k = arr.shape
    if n < 1:
        raise InputError(f"{name}: no samples")
    if not 1 <= k <= MAX_AXES:
        raise InputError(f"{name}: expected 1 to {MAX_AXES} columns, got {k}")
    # float32 and integers widen exactly to float64; nothing is ever narrowed.
    arr = np.ascontiguousarray(arr, dtype=np.float64)
    if check_finite:
        _check_finite(arr, name)
    return arr


def _check_finite(arr: np.ndarray, name: str = "samples") -> None:
    """InputError naming the first non-finite sample's row and column."""
    finite = np.isfinite(arr)
    if not finite.all():
        row, col = np.argwhere(~finite)[0]
        raise InputError(
            f"{name}: non-finite value {arr[row, col]} at row {row}, column {col} "
            "(remove or interpolate NaN samples before filtering)"
        )


def _per_axis(value: Any, k: int, name: str, *, positive: bool) -> np.ndarray:
    """A scalar or (k,) parameter as a (k,) float64 array, checked for its domain."""
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 2 and arr.shape == (k, k):
        if np.count_nonzero(arr - np.diag(np.diag(arr))):
            raise InputError(f"{name}: only diagonal matrices are supported (axes independent)")
        arr = np.diag(arr)
    if arr.size == 1 and arr.ndim <= 1:
        arr = np.full(k, float(arr.reshape(-1)[0]))
    if arr.shape != (k,):
        raise InputError(f"{name}: expected a number or {k} values, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise InputError(f"{name}: must be finite, got {arr.tolist()}")
    if positive and (arr <= 0).any():
        raise InputError(f"{name}: must be > 0, got {arr.tolist()}")
    if not positive and (arr < 0).any():
        raise InputError(f"{name}: must be >= 0, got {arr.tolist()}")
    return np.ascontiguousarray(arr)


def _check_fs(fs: float) -> float:
    fs = float(fs)
    if not math.isfinite(fs) or fs <= 0:
        raise InputError(f"fs: sample rate must be a positive number of Hz, got {fs}")
    return fs


def _check_model(model: str) -> str:
    if model not in MODELS:
        raise InputError(f"model: expected one of {MODELS}, got {model!r}")
    return model


def _report(progress: ProgressCallback | None, fraction: float) -> None:
    if progress is not None and progress(min(max(fraction, 0.0), 1.0)) is False:
        raise Cancelled(f"cancelled at {100.0 * fraction:.0f} %")
