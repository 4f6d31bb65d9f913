"""The gyroscope unit vote's tilt predictions (io/units.py) against their first, plain numpy
form (the oracle: the median of every step, the norm of every smoothed row): the same spans
and the same predicted and measured gravity directions, bit for bit."""

from __future__ import annotations

import math

import numpy as np
import pytest

from imulab.core.units import GRAVITY
from imulab.io import units
from imulab.sim import simulate


def tilt_twin(gyr, acc, t, scales, span_s):  # type: ignore[no-untyped-def]
    """tilt_predictions as first written (full-length temporaries)."""
    rate = 1.0 / float(np.median(np.diff(t)))
    span = int(round(span_s * rate))
    avg = max(1, int(round(0.05 * rate)))
    empty = np.zeros((0, 3))
    if span < 4 or acc.shape[0] < span + avg + 1:
        return [empty for _ in scales], empty, empty
    kernel = np.ones(avg) / avg
    smooth = np.column_stack([np.convolve(acc[:, i], kernel, mode="same") for i in range(3)])
    quiet = np.abs(np.linalg.norm(smooth, axis=1) - GRAVITY) < 0.05 * GRAVITY
    starts = np.arange(0, acc.shape[0] - span - 1, max(1, span // 4))
    starts = starts[quiet[starts] & quiet[starts + span]]
    if starts.size > 400:
        starts = starts[np.linspace(0, starts.size - 1, 400).astype(int)]
    if starts.size == 0:
        return [empty for _ in scales], empty, empty
    v0 = smooth[starts] / np.linalg.norm(smooth[starts], axis=1, keepdims=True)
    out = []
    for scale in scales:
        v = v0
        for k in range(span):
            i = starts + k
            v = units._rotate(v, gyr[i] * scale, t[i + 1] - t[i])
        out.append(v)
    return out, smooth[starts + span], v0


@pytest.mark.parametrize("profile", ["slow-rotation", "static"])
def test_tilt_predictions_equal_their_numpy_twin(profile: str) -> None:
    log = simulate(duration=120.0, rate=200.0, profile=profile, seed=5).log
    t = log.t + np.random.default_rng(1).uniform(0, 1e-4, log.n)  # a jittered time base
    t.sort()
    scales = (1.0, math.pi / 180.0)
    got = units.tilt_predictions(log.gyr, log.acc, t, scales, 1.0)
    want = tilt_twin(log.gyr, log.acc, t, scales, 1.0)
    assert got[1].shape[0] > 0
    for a, b in zip(got[0], want[0], strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(got[1], want[1])
    np.testing.assert_array_equal(got[2], want[2])
