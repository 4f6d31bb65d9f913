"""The estimator's outputs, bit for bit, against those recorded before ``ahrs_step`` was split.

Oracle: SHA-256 (first 16 hex digits) of q, bias, the flags and the lag estimate, recorded on
2026-12-17 with the single-function ``ahrs_step`` (commit fafb35b) on simulated logs (generated
here, seeded) and on BROAD trial 25 (skipped without the shared data). The parameters are the
ones of that recording, pinned here, with every feature added since switched off, so the split
into named steps (and any later refactor) must reproduce the same bits. Recorded on x86-64 with
gcc: other platforms may round libm differently, so the test runs on x86-64 only.
"""

from __future__ import annotations

import hashlib
import math
import platform
from pathlib import Path

import numpy as np
import pytest

from imulab.core.ahrs import AhrsParams, AhrsResult, run_ahrs_full
from imulab.sim import MagneticDisturbance, simulate

pytestmark = pytest.mark.skipif(
    platform.machine() not in ("x86_64", "AMD64"), reason="digests recorded on x86-64"
)

_DEG = math.pi / 180.0

#: The parameters of the recording (the defaults of commit fafb35b).
RECORDED_PARAMS = AhrsParams(
    tau_acc=3.0,
    tau_acc_rest=0.5,
    tau_mag=30.0,
    gyr_noise=0.005 * _DEG,
    acc_noise=400e-6 * 9.80665,
    rest_k=3.0,
    rest_gyr_floor=0.2 * _DEG,
    rest_acc_floor=0.05,
    rest_tau=0.5,
    rest_min_time=1.5,
    bias_tau_rest=10.0,
    bias_tau_motion=30.0,
    bias_sigma_init=0.5 * _DEG,
    bias_sigma_motion=0.02 * _DEG,
    bias_drift=1e-5,
    bias_mag=1.0,
    bias_acc_th=1.0,
    bias_max=10.0 * _DEG,
    mag_norm_th=0.1,
    mag_dip_th=10.0 * _DEG,
    mag_ref_tau=20.0,
    mag_new_time=20.0,
    mag_new_min_gyr=20.0 * _DEG,
    mag_delay=0.0,
    mag_delay_auto=1.0,
    mag_gyr_ref=0.0,  # the features added since, off
    mag_head_th=0.0,
    rest_bias_th=0.0,
    rest_kalman=0.0,
    mag_hi_tau=0.0,
    rest_clip=0.0,
    tau_mag_offline=0.0,
)

CASES = {
    "slow": dict(duration=60.0, rate=200.0, profile="slow-rotation", seed=1),
    "fast_dist": dict(
        duration=60.0,
        rate=200.0,
        profile="fast-rotation",
        seed=2,
        disturbance=MagneticDisturbance(20.0, 35.0, (30.0, 0.0, 0.0)),
    ),
    "vehicle": dict(duration=60.0, rate=100.0, profile="vehicle", sensor="phone", seed=3),
}

#: (case, offline, 9-axis) -> digest, recorded before the split.
RECORDED = {
    ("slow", False, True): "07f36c6b43f38a67",
    ("slow", False, False): "2baebcfd3052eb08",
    ("slow", True, True): "04ca803becc8e23d",
    ("slow", True, False): "eb541068e434349d",
    ("fast_dist", False, True): "11c174269da108ac",
    ("fast_dist", False, False): "023471824bbb381c",
    ("fast_dist", True, True): "f68d279792ffdd69",
    ("fast_dist", True, False): "fd6597c8404ef60d",
    ("vehicle", False, True): "aa355005c96836ba",
    ("vehicle", False, False): "6764e6a75366844f",
    ("vehicle", True, True): "eeab1651e9f14e73",
    ("vehicle", True, False): "d6515aeee413194f",
}
RECORDED_BROAD25 = {False: "69b13ae51d4221e8", True: "ed2d96f54fb95b7e"}

BROAD25 = (
    Path(__file__).resolve().parents[2].parent
    / "shared"
    / "data"
    / "broad"
    / "25_disturbed_tapping_B.csv.gz"
)


def digest(r: AhrsResult) -> str:
    """First 16 hex digits of the SHA-256 of every output array's bytes and the lag."""
    h = hashlib.sha256()
    for a in (r.q, r.bias, r.rest, r.mag_disturbed, r.mag_new_field):
        h.update(np.ascontiguousarray(a).tobytes())
    h.update(np.float64(r.mag_delay).tobytes())
    return h.hexdigest()[:16]


@pytest.mark.parametrize("case", sorted(CASES))
def test_outputs_match_the_recording(case: str) -> None:
    log = simulate(**CASES[case]).log  # type: ignore[arg-type]
    for offline in (False, True):
        for nine_axis in (True, False):
            mag = log.mag if nine_axis else None
            r = run_ahrs_full(log.acc, log.gyr, mag, log.rate, RECORDED_PARAMS, offline)
            assert digest(r) == RECORDED[(case, offline, nine_axis)], (offline, nine_axis)


def test_a_changed_parameter_changes_the_digest() -> None:
    """The digest sees a one-ulp-scale change of behaviour (the oracle can fail)."""
    log = simulate(**CASES["slow"]).log  # type: ignore[arg-type]
    p = AhrsParams(**{**RECORDED_PARAMS.as_dict(), "tau_mag": 30.0 * (1 + 1e-12)})
    r = run_ahrs_full(log.acc, log.gyr, log.mag, log.rate, p)
    assert digest(r) != RECORDED[("slow", False, True)]


@pytest.mark.skipif(not BROAD25.exists(), reason=f"{BROAD25} absent (shared reference data)")
def test_broad_trial_25_matches_the_recording() -> None:
    pd = pytest.importorskip("pandas")
    d = pd.read_csv(BROAD25)

    def cols(*names: str) -> np.ndarray:
        return np.ascontiguousarray(d[list(names)].to_numpy(dtype=np.float64))

    acc, gyr = cols("acc_x", "acc_y", "acc_z"), cols("gyr_x", "gyr_y", "gyr_z")
    mag = cols("mag_x", "mag_y", "mag_z")
    for offline in (False, True):
        r = run_ahrs_full(acc, gyr, mag, 285.714, RECORDED_PARAMS, offline)
        assert digest(r) == RECORDED_BROAD25[offline], offline
