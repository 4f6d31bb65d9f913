"""Kalman benchmarks: our diagonal filter against FilterPy's KalmanFilter, in the same run.

Input: 190,001 x 3 samples (the length of the thesis's HRC-AUV log) of a random walk plus white
noise. Anchor: ``filterpy.kalman.KalmanFilter(dim_x=3, dim_z=3)`` with F = H = I and the same
diagonal Q, R, P0, run sample by sample (predict, update), which is how FilterPy is used. In quick
mode FilterPy runs on a 20,000-sample prefix and its time is scaled linearly to 190,001 samples
(its cost per sample is constant); the row's note says so. The same prefix checks that both
filters agree.

Throughput rows (unit "M samples/s", a sample being one 3-axis row): the public
``kalman_filter`` (validation and allocation included), the bare C call, ``rts_smooth`` (forward
plus backward pass) and the constant-velocity filter.
"""

from __future__ import annotations

import math
import time

import numpy as np

from imulab import _core
from imulab.bench import BenchRow, median_time
from imulab.core.kalman import kalman_filter, rts_smooth

N = 190_001
FS = 100.0
QUICK_PREFIX = 20_000
Q = np.array([1e-4, 2e-4, 5e-5])
R = np.array([1e-2, 2e-2, 5e-3])
P0 = R.copy()
TARGET_RATIO = 1000.0
TARGET_RATE = 70.0  # M samples/s, docs/algorithms.md, "Kalman filter"


def _signal(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    truth = np.cumsum(rng.normal(0.0, 0.01, (n, 3)), axis=0)
    return np.ascontiguousarray(truth + rng.normal(0.0, 0.1, (n, 3)))


def _filterpy(y: np.ndarray) -> np.ndarray:
    """FilterPy's per-sample loop, initialised like ours (x_0 = y_0, P_0 = P0)."""
    # lazy: filterpy is the optional anchor (bench extra); without it the row says so
    from filterpy.kalman import KalmanFilter

    kf = KalmanFilter(dim_x=3, dim_z=3)
    kf.F = np.eye(3)
    kf.H = np.eye(3)
    kf.Q = np.diag(Q)
    kf.R = np.diag(R)
    kf.P = np.diag(P0)
    kf.x = y[0].reshape(3, 1).copy()
    out = np.empty_like(y)
    out[0] = y[0]
    for i in range(1, y.shape[0]):
        kf.predict()
        kf.update(y[i])
        out[i] = kf.x[:, 0]
    return out


def _rate_row(name: str, seconds: float, note: str, goal: bool) -> BenchRow:
    """A throughput row; ``goal`` rows carry the C target, the others are facts."""
    rate = N / seconds / 1e6
    return BenchRow(
        name=name,
        ours_s=rate,
        anchor="",
        anchor_s=math.nan,
        ratio=math.nan,
        target=f">= {TARGET_RATE:g} M/s" if goal else "-",
        ok=rate >= TARGET_RATE if goal else True,
        note=note,
        unit="M samples/s",
    )


def _timings(y: np.ndarray, repeats: int) -> dict[str, float]:
    """Median seconds of each timed call on ``y`` (public API, bare C calls, smoother, CV)."""
    out_x = np.empty_like(y)
    out_p = np.empty_like(y)
    state = np.zeros((2, 3))
    back_x, back_p = out_x.copy(), out_p.copy()
    cv_state = np.zeros((5, 3))
    cv_out = [np.empty_like(y) for _ in range(3)]
    calls = {
        "ours": lambda: kalman_filter(y, FS, Q, R, p0=P0),
        "fresh": lambda: (np.zeros_like(y), np.zeros_like(y)),
        "bare": lambda: _core.kf_rw_run(y, Q, R, P0, state, False, out_x, out_p),
        "smooth": lambda: rts_smooth(y, FS, Q, R, p0=P0),
        "backward": lambda: _core.kf_rw_smooth(out_x, out_p, Q, back_x, back_p),
        "cv": lambda: kalman_filter(y, FS, Q * 100.0, R, model="constant-velocity"),
        "cv_bare": lambda: _core.kf_cv_run(
            y, 1.0 / FS, Q * 100.0, R, R, R, cv_state, False, *cv_out, None, None
        ),
    }
    return {name: median_time(fn, repeats) for name, fn in calls.items()}


def _anchor_row(y: np.ndarray, ours: float, quick: bool) -> BenchRow:
    """Ours against FilterPy (timed once, on a prefix in quick mode), with their agreement."""
    name = f"kalman filter {N:,} x 3 (random walk)"
    try:
        # lazy: filterpy is the optional anchor (bench extra)
        import filterpy
    except ImportError:
        return BenchRow(
            name=name,
            ours_s=ours,
            anchor="filterpy (not installed)",
            anchor_s=math.nan,
            ratio=math.nan,
            target=f">= {TARGET_RATIO:g}x",
            ok=False,
            note="pip install imulab[bench] to measure the anchor",
        )
    n_anchor = QUICK_PREFIX if quick else N
    prefix = y[:n_anchor]
    t0 = time.perf_counter()
    theirs = _filterpy(prefix)
    t_anchor = (time.perf_counter() - t0) * (N / n_anchor)
    agree = float(np.max(np.abs(theirs - kalman_filter(prefix, FS, Q, R, p0=P0).x)))
    scaled = (
        f"FilterPy timed once on a {n_anchor:,}-sample prefix and scaled x{N / n_anchor:.2f}; "
        if quick
        else "FilterPy timed once on all samples; "
    )
    ratio = t_anchor / ours
    return BenchRow(
        name=name,
        ours_s=ours,
        anchor=f"filterpy {filterpy.__version__} KalmanFilter",
        anchor_s=t_anchor,
        ratio=ratio,
        target=f">= {TARGET_RATIO:g}x",
        ok=ratio >= TARGET_RATIO,
        note=scaled + f"max |ours - FilterPy| = {agree:.1e}",
    )


def run(quick: bool) -> list[BenchRow]:
    """Time ours and FilterPy on 190,001 x 3 samples; see the module docstring."""
    y = _signal(N)
    t = _timings(y, 11 if quick else 21)
    api = "public API, allocation of the (n, 3) outputs included"
    return [
        _anchor_row(y, t["ours"], quick),
        _rate_row("kalman_filter throughput (random walk)", t["ours"], api, False),
        _rate_row(
            "floor: two fresh (n, 3) outputs (np.zeros)",
            t["fresh"],
            "page faults of new memory; slow when the machine is loaded",
            False,
        ),
        _rate_row("kf_rw_run throughput (bare C call)", t["bare"], "preallocated outputs", True),
        _rate_row("rts_smooth throughput (forward + backward)", t["smooth"], api, False),
        _rate_row("kf_rw_smooth throughput (backward pass)", t["backward"], "bare C call", True),
        _rate_row("kalman_filter throughput (constant velocity)", t["cv"], api, False),
        _rate_row("kf_cv_run throughput (bare C call)", t["cv_bare"], "preallocated", False),
    ]
