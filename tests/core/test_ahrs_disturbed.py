"""The estimator on the simulator's disturbed scenarios, one test per disturbance kind.

Logs: ``imulab.sim.presets.disturbed_scenario`` (MPU-6050 noise and turn-on biases, magnetometer
calibrated, 120 s at 200 Hz, seed 0), generated here. Oracle: the simulator's true orientation
and gyro bias, scored with BROAD's metric (total RMSE over movement samples, deg). Each bound is
what the defaults measured (2026-12-17) plus a margin; where a feature exists for the
disturbance, the test also checks that switching it off costs accuracy (the feature is what
holds the bound).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest

from imulab.core.ahrs import AhrsParams, AhrsResult, run_ahrs_full
from imulab.eval.metrics import attitude_errors
from imulab.sim import Simulation, simulate
from imulab.sim.presets import disturbed_scenario

_DEG = math.pi / 180.0

#: The disturbance handling switched off (the estimator before it).
FEATURES_OFF = replace(
    AhrsParams(), tau_mag=30.0, mag_gyr_ref=0.0, mag_head_th=0.0, mag_hi_tau=0.0, rest_clip=0.0
)


def _run(kind: str, p: AhrsParams, offline: bool = False) -> tuple[Simulation, AhrsResult, float]:
    sim = simulate(**disturbed_scenario(kind, seed=0))  # type: ignore[arg-type]
    log = sim.log
    r = run_ahrs_full(log.acc, log.gyr, log.mag, log.rate, p, offline=offline)
    err = attitude_errors(r.q, log.q_ref, log.movement).total_rmse_deg  # type: ignore[arg-type]
    return sim, r, err


def _bias_error_dps(sim: Simulation, r: AhrsResult) -> float:
    """Largest |estimated - true| gyro bias component at the end of the log, deg/s."""
    return float(np.degrees(np.abs(r.bias[-1] - sim.truth.gyr_bias[-1]).max()))


def test_room_disturbance() -> None:
    # four earth-fixed disturbances of 8 to 30 uT, 3 to 15 s: the norm/dip gate misses part of
    # them, the heading-disagreement gate holds the heading on the gyro through the rest
    sim, r, err = _run("room", AhrsParams())
    assert err < 2.6  # measured 2.33
    assert r.mag_disturbed.any()
    _, _, err_off = _run("room", FEATURES_OFF)
    assert err_off > 2.5 * err  # measured 7.31
    _, _, err_offline = _run("room", AhrsParams(), offline=True)
    assert err_offline < 2.5  # measured 2.25


def test_moving_hard_iron() -> None:
    # a 32 uT magnet attached to the sensor at 40 s: rejected, then the sphere fit finds the
    # offset and the corrected field is accepted as the new reference
    sim, r, err = _run("hard-iron", AhrsParams())
    assert err < 2.1  # measured 1.84
    t_new = np.nonzero(r.mag_new_field)[0] / sim.log.rate
    assert t_new.size >= 1 and 40.0 < t_new[0] < 80.0  # measured 69.1 s
    assert not r.mag_disturbed[int(90 * sim.log.rate) :].any()  # heading on the mag again
    _, _, err_nohi = _run("hard-iron", replace(AhrsParams(), mag_hi_tau=0.0), offline=True)
    _, _, err_offline = _run("hard-iron", AhrsParams(), offline=True)
    assert err_offline < 1.7  # measured 1.45
    assert err_nohi > 1.3 * err_offline  # measured 2.85 without the fit


def test_vibration() -> None:
    # a 45 Hz buzz of 0.3 rad/s and 3 m/s^2 through the motion: no rest is detected in it, so
    # the bias never learns the buzz
    sim, r, err = _run("vibration", AhrsParams())
    assert err < 2.1  # measured 1.84
    assert r.rest[sim.log.movement].mean() < 0.01  # type: ignore[index]
    assert _bias_error_dps(sim, r) < 0.05  # measured 0.013 deg/s


def test_tapping() -> None:
    # a 20 ms tap of 40 m/s^2 and 2 rad/s every 2.5 s
    sim, r, err = _run("tapping", AhrsParams())
    assert err < 2.1  # measured 1.84
    assert r.rest[sim.log.movement].mean() < 0.01  # type: ignore[index]
    assert _bias_error_dps(sim, r) < 0.05  # measured 0.012 deg/s


def test_rests_inside_fast_rotation() -> None:
    # fast rotation (up to 260 deg/s) with a 3 s rest every 10 s: the rests are detected, the
    # bias update weighs them against what is known, and the heading gain follows the rotation
    sim, r, err = _run("breaks", AhrsParams())
    assert err < 3.3  # measured 3.01
    # still samples: the 5 s rests at both ends and the 3 s breaks; measured 0.23 (0.09 without
    # rest_clip, whose detector is still settling when a break ends)
    assert r.rest[~sim.log.movement].mean() > 0.15  # type: ignore[operator]
    assert _bias_error_dps(sim, r) < 0.06  # measured 0.033 deg/s
    _, _, err_off = _run("breaks", FEATURES_OFF)
    assert err_off > 1.1 * err  # measured 3.50


@pytest.mark.parametrize("kind", ["room", "hard-iron", "vibration", "tapping", "breaks"])
def test_offline_is_better_than_online(kind: str) -> None:
    _, _, on = _run(kind, AhrsParams())
    _, _, off = _run(kind, AhrsParams(), offline=True)
    assert off < on
