"""The binding releases the GIL during C calls (STYLE.md rule 6: count ticks, not timings).

A worker thread runs one long C call that fills a NaN-prefilled output array row by row. The main
thread spins and counts the ticks at which it sees the output *partly* written (the first row
the C loop writes is done, the last one is not yet). Such a tick can only happen while the worker
is inside the C call, and only if that call released the GIL: with the GIL held, the whole array
is written before the main thread can run again, and the count is exactly 0. Wall-clock timing
plays no part, so the test holds on a loaded machine.
"""

from __future__ import annotations

import math
import sys
import threading
from collections.abc import Callable

import numpy as np
import pytest

from imulab import _core

N = 8_000_000  # one column: tens of milliseconds inside one C call


def ticks_inside(
    call: Callable[[], object],
    out: np.ndarray,
    first: int,
    last: int,
    first_col: int = 0,
    last_col: int = 0,
) -> int:
    """Main-thread ticks at which out[first, first_col] is written and out[last, last_col] is
    not, while ``call`` runs in a worker thread."""
    done = threading.Event()
    errors: list[BaseException] = []

    def worker() -> None:
        try:
            call()
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)
        finally:
            done.set()

    old = sys.getswitchinterval()
    sys.setswitchinterval(1e-4)  # let the worker start quickly
    try:
        thread = threading.Thread(target=worker)
        thread.start()
        inside = 0
        while not done.is_set():
            if not math.isnan(out[first, first_col]) and math.isnan(out[last, last_col]):
                inside += 1
        thread.join()
    finally:
        sys.setswitchinterval(old)
    if errors:
        raise errors[0]
    return inside


@pytest.fixture(scope="module")
def samples() -> np.ndarray:
    return np.random.default_rng(0).normal(size=(N, 1))


def test_filter_releases_the_gil(samples):
    q, r = np.array([1e-4]), np.array([1e-2])
    state = np.zeros((2, 1))
    out = np.full((N, 1), np.nan)
    inside = ticks_inside(
        lambda: _core.kf_rw_run(samples, q, r, r, state, False, out, None), out, 0, N - 1
    )
    assert inside > 100, f"the main thread ran only {inside} times while the filter was in C"
    assert np.isfinite(out).all()  # the call ran to the end


def test_smoother_releases_the_gil(samples):
    q = np.array([1e-4])
    p = np.full((N, 1), 1e-3)
    out = np.full((N, 1), np.nan)
    # The backward pass writes the last row first and row 0 last.
    inside = ticks_inside(lambda: _core.kf_rw_smooth(samples, p, q, out, None), out, N - 1, 0)
    assert inside > 100, f"the main thread ran only {inside} times while the smoother was in C"
    assert np.isfinite(out).all()


def test_constant_velocity_filter_releases_the_gil(samples):
    n = N // 4
    ones = np.ones(1)
    state = np.zeros((5, 1))
    out = np.full((n, 1), np.nan)
    inside = ticks_inside(
        lambda: _core.kf_cv_run(
            samples[:n], 0.01, ones, ones, ones, ones, state, False, out, None, None, None, None
        ),
        out,
        0,
        n - 1,
    )
    assert inside > 100, f"the main thread ran only {inside} times while the filter was in C"


def test_allan_releases_the_gil() -> None:
    """The binding writes each column's AVARs when that column is done: ticks with column 0
    written and column 1 not yet happen only while column 1 is computed in C without the GIL."""
    y = np.random.default_rng(1).standard_normal((4_000_000, 2))
    m = np.array([2.0**j for j in range(19)])
    out = np.full((m.size, 2), np.nan)
    inside = ticks_inside(
        lambda: _core.allan_overlapping(y, m, out, blocked=False), out, 0, m.size - 1, 0, 1
    )
    assert inside > 100, f"the main thread ran only {inside} times while the OADEV was in C"
    assert np.isfinite(out).all()
