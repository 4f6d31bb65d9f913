"""imulab's estimator on the nine shared BROAD trials (Laidig et al., Data 6(7):72, 2021).

BROAD data licence CC BY 4.0.

BROAD's metric over movement samples: q_err = q_est * conj(q_ref); total = 2 acos(|w|),
heading = 2 atan(|z / w|), inclination = 2 acos(sqrt(w^2 + z^2)); RMSE = sqrt(nanmean(e^2)),
computed here independently of eval/metrics.py.

The default parameters were chosen on these nine trials (and on simulated disturbed logs) by
scripts/choose_estimator_params.py, so these are in-sample figures: the bounds below are what the
defaults measured (2026-12-17) plus 5 % + 0.05 deg, a regression guard, not a claim about unseen
data. The script's leave-one-trial-out figures (in docs/notes-estimator.md) are the honest
predictor. Skips when the shared data (IMULAB_SHARED_DATA) is absent.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from shareddata import needs_shared, shared_file

from imulab.core.ahrs import run_ahrs

TRIALS = {
    "02": "02_undisturbed_slow_rotation_B",
    "05": "05_undisturbed_slow_rotation_with_breaks_B",
    "06": "06_undisturbed_fast_rotation_A",
    "07": "07_undisturbed_fast_rotation_B",
    "15": "15_undisturbed_fast_translation_A",
    "25": "25_disturbed_tapping_B",
    "26": "26_disturbed_phone_vibration_A",
    "29": "29_disturbed_stationary_magnet_B",
    "33": "33_disturbed_attached_magnet_2cm",
}
FS = 285.714

#: Total RMSE (deg), online and offline, of the defaults (in-sample), 2026-12-17.
MEASURED = {
    "02": (1.164, 0.565),
    "05": (0.766, 0.421),
    "06": (3.744, 3.693),
    "07": (1.697, 1.308),
    "15": (2.168, 2.189),
    "25": (1.785, 0.965),
    "26": (1.612, 1.490),
    "29": (2.155, 1.372),
    "33": (1.561, 1.398),
}

pytestmark = [pytest.mark.shared, *(needs_shared("broad", f"{t}.csv.gz") for t in TRIALS.values())]


def _load(trial: str) -> tuple[np.ndarray, ...]:
    d = pd.read_csv(shared_file("broad", f"{trial}.csv.gz"))

    def cols(*names: str) -> np.ndarray:
        return np.ascontiguousarray(d[list(names)].to_numpy(dtype=np.float64))

    return (
        cols("acc_x", "acc_y", "acc_z"),
        cols("gyr_x", "gyr_y", "gyr_z"),
        cols("mag_x", "mag_y", "mag_z"),
        cols("qw", "qx", "qy", "qz"),
        d["movement"].to_numpy() > 0,
    )


def broad_rmse(q_est: np.ndarray, q_ref: np.ndarray, movement: np.ndarray) -> np.ndarray:
    """(total, heading, inclination) RMSE in degrees, BROAD's definitions."""
    a, b = q_est[movement], q_ref[movement] * np.array([1.0, -1.0, -1.0, -1.0])
    w = a[:, 0] * b[:, 0] - a[:, 1] * b[:, 1] - a[:, 2] * b[:, 2] - a[:, 3] * b[:, 3]
    z = a[:, 0] * b[:, 3] + a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1] + a[:, 3] * b[:, 0]
    with np.errstate(invalid="ignore", divide="ignore"):
        total = 2 * np.arccos(np.clip(np.abs(w), 0, 1))
        heading = 2 * np.arctan(np.abs(z / w))
        incl = 2 * np.arccos(np.clip(np.sqrt(w**2 + z**2), 0, 1))
    return np.array([np.degrees(np.sqrt(np.nanmean(e**2))) for e in (total, heading, incl)])


@pytest.fixture(scope="module")
def trials() -> dict[str, tuple[np.ndarray, ...]]:
    return {k: _load(name) for k, name in TRIALS.items()}


@pytest.fixture(scope="module")
def ours(trials: dict[str, tuple[np.ndarray, ...]]) -> dict[str, tuple[float, float]]:
    out = {}
    for k, (acc, gyr, mag, q_ref, mv) in trials.items():
        on = broad_rmse(run_ahrs(acc, gyr, mag, FS), q_ref, mv)[0]
        off = broad_rmse(run_ahrs(acc, gyr, mag, FS, offline=True), q_ref, mv)[0]
        out[k] = (float(on), float(off))
    return out


@pytest.mark.parametrize("trial", sorted(TRIALS))
def test_each_trial_within_its_measured_bound(
    trial: str, ours: dict[str, tuple[float, float]]
) -> None:
    for mode, got, measured in zip(
        ("online", "offline"), ours[trial], MEASURED[trial], strict=True
    ):
        assert got < 1.05 * measured + 0.05, (trial, mode, got, measured)


def test_offline_beats_online_on_average(ours: dict[str, tuple[float, float]]) -> None:
    on, off = np.mean(list(ours.values()), axis=0)
    assert off < 0.85 * on  # measured 1.49 vs 1.85


def test_against_vqf_in_the_same_run(
    trials: dict[str, tuple[np.ndarray, ...]], ours: dict[str, tuple[float, float]]
) -> None:
    import vqf  # the bench extra, installed by scripts/test

    theirs = {}
    for k, (acc, gyr, mag, q_ref, mv) in trials.items():
        on = vqf.VQF(1.0 / FS).updateBatch(gyr, acc, mag)["quat9D"]
        off = vqf.offlineVQF(gyr, acc, mag, 1.0 / FS)["quat9D"]
        theirs[k] = (broad_rmse(on, q_ref, mv)[0], broad_rmse(off, q_ref, mv)[0])
    v_on, v_off = np.mean(list(theirs.values()), axis=0)
    assert v_on == pytest.approx(2.219, abs=0.02)  # VQF 9D default, as in the data README
    o_on, o_off = np.mean(list(ours.values()), axis=0)
    assert o_on < 0.87 * v_on  # measured 0.83 (in-sample; held-out 0.85)
    assert o_off < 0.85 * v_off  # measured 0.81 (in-sample; held-out 0.81)
    worst = max(ours[k][0] / theirs[k][0] for k in TRIALS)
    assert worst < 1.15  # measured 1.10 (trial 25, tapping; held-out 1.26)
