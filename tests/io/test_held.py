"""Held (sample-and-hold) channels: a magnetometer slower than the IMU, written at the IMU rate."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from imulab.core.kalman import filter_log
from imulab.io.loader import load

G0 = 9.80665


def _held_log(n: int = 20000, rate: float = 100.0, every: int = 5, sigma: float = 0.3) -> bytes:
    """A static log at ``rate`` whose magnetometer updates every ``every`` samples (white noise
    of std ``sigma`` uT per update) and holds its value in between."""
    rng = np.random.default_rng(7)
    t = np.arange(n) / rate
    acc = np.array([0.0, 0.0, G0]) + 0.02 * rng.standard_normal((n, 3))
    gyr = 0.002 * rng.standard_normal((n, 3))
    fresh = np.array([20.0, 0.0, -40.0]) + sigma * rng.standard_normal((n // every, 3))
    mag = np.repeat(fresh, every, axis=0)
    lines = ["t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z"]
    lines += [",".join(f"{v:.9g}" for v in row) for row in np.column_stack([t, acc, gyr, mag])]
    return ("\n".join(lines) + "\n").encode()


def test_held_magnetometer_is_detected_with_its_update_instants() -> None:
    log = load(_held_log(), filename="held.csv")
    idx = log.updates["mag"]
    assert_allclose(idx, np.arange(0, 20000, 5))
    samples, rate = log.own_samples("mag")
    assert samples.shape == (4000, 3)
    assert_allclose(rate, 20.0, rtol=1e-9)
    assert "acc" not in log.updates and "gyr" not in log.updates
    assert any("mag holds its value between updates: 4000 updates" in w for w in log.warnings)


def test_noise_model_preset_fits_the_held_channel_on_its_own_updates() -> None:
    log = load(_held_log(sigma=0.3), filename="held.csv")
    run = filter_log(log, preset="noise-model")
    r = np.asarray(run.params["mag"]["r"])
    # White noise of std 0.3 uT per update: R (one sample's variance) = 0.09 uT^2 per axis.
    assert_allclose(r, 0.09, rtol=0.15)
