"""Every IMU log in the shared reference data loads without hand editing (skipped when it is
absent; a failure under IMULAB_REQUIRE_SHARED=1). Oracles: the data README's figures."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose
from shareddata import (
    broad_missing_rows_range,
    broad_readme_trials,
    broad_trials,
    needs_shared,
    shared_file,
)

from imulab.io.export import to_csv_bytes
from imulab.io.loader import load

pytestmark = [pytest.mark.shared, needs_shared("README.md")]

BROAD = broad_trials()


def _at_rest(gyr: np.ndarray, window: int = 50) -> np.ndarray:
    """Indices of samples whose windowed |gyr| stays below 0.05 rad/s."""
    norm = np.linalg.norm(gyr, axis=1)
    still = np.convolve(norm < 0.05, np.ones(window), mode="same") == window
    return np.flatnonzero(still)


def test_fusion_sample_units_converted() -> None:
    # x-io Fusion's example log: Time (s), Gyroscope X (deg/s), Accelerometer X (g), Magnetometer
    # X (uT), about 100 Hz with jittery timestamps ($IMULAB_SHARED_DATA/README.md).
    log = load(shared_file("fusion_sample", "sensor_data.csv.gz"))
    assert log.units == {"t": "s", "acc": "g", "gyr": "deg/s", "mag": "uT"}
    assert log.mapping["gyr_x"] == "Gyroscope X (deg/s)"
    assert log.mapping["acc_z"] == "Accelerometer Z (g)"
    assert 130.0 < log.duration < 140.0 and 95.0 < log.rate < 105.0
    rest = _at_rest(log.gyr)
    assert rest.size > 500
    # At rest |specific force| is g0 (within the accelerometer's scale error).
    assert_allclose(np.median(np.linalg.norm(log.acc[rest], axis=1)), 9.80665, rtol=0.02)
    # Converted to rad/s: raw deg/s would be ~57 times larger than these.
    assert np.max(np.abs(log.gyr)) < 20.0
    assert any(w.startswith("timestamp jitter") for w in log.warnings)
    assert 20.0 < np.median(np.linalg.norm(log.mag, axis=1)) < 70.0  # Earth's field in uT


def test_broad_trials_are_the_ones_the_readme_lists() -> None:
    assert [p.name[:2] for p in BROAD] == broad_readme_trials()


@pytest.mark.parametrize("path", BROAD, ids=[p.name[:2] for p in BROAD])
def test_broad_reference_and_movement(path: Path) -> None:
    log = load(path)
    assert log.sensors() == ("acc", "gyr", "mag")
    assert_allclose(log.rate, 285.714, rtol=1e-5)
    assert log.q_ref is not None and log.movement is not None
    missing = np.isnan(log.q_ref).all(axis=1)
    fewest, most = broad_missing_rows_range()  # README: rows where the optical system lost the body
    assert fewest <= missing.sum() <= most
    assert_allclose(np.linalg.norm(log.q_ref[~missing], axis=1), 1.0, atol=1e-5)
    assert 0.3 < log.movement.mean() < 0.8 and log.movement.dtype == bool
    assert log.units["mag"] == "uT"
    back = load(to_csv_bytes(log))
    np.testing.assert_array_equal(back.q_ref, log.q_ref)
    np.testing.assert_array_equal(back.acc, log.acc)


def test_adis16405_million_rows() -> None:
    log = load(shared_file("adis16405", "adis_16405_imu1_full.csv.gz"))
    assert log.n == 1_000_000 and log.mag is None and log.q_ref is None
    assert_allclose(log.rate, 100.0, rtol=1e-9)
    assert_allclose(log.duration, 9999.99, rtol=1e-12)
    # Mounted upside down: acc_z about -1.016 g (README).
    assert_allclose(np.mean(log.acc[:, 2]) / 9.80665, -1.016, atol=0.005)


def test_vqf_testdata() -> None:
    log = load(shared_file("vqf_testdata", "imu_data.csv.gz"))
    assert log.sensors() == ("acc", "gyr", "mag")
    assert_allclose(log.rate, 285.714, rtol=1e-5)
    assert 46.0 < log.duration < 48.0
