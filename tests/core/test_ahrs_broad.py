"""imulab's estimator on real BROAD trials (Laidig et al., Data 6(7):72, 2021; CC BY 4.0).

BROAD's metric over movement samples: q_err = q_est * conj(q_ref); total = 2 acos(|w|),
heading = 2 atan(|z / w|), inclination = 2 acos(sqrt(w^2 + z^2)); RMSE = sqrt(nanmean(e^2)).
The thresholds are what these trials measured (2026-12-12, default parameters) plus a margin:
forward 1.10 / 0.67 deg total on trials 02 / 05 (inclination 0.44 / 0.36), offline 0.61 / 0.42,
VQF 2.1.2 (9D defaults, same run) 1.38 / 0.99. Skips when the shared data is absent.
"""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from shareddata import needs_shared, shared_file

from imulab.core.ahrs import run_ahrs

TRIALS = ("02_undisturbed_slow_rotation_B", "05_undisturbed_slow_rotation_with_breaks_B")
FS = 285.714

pytestmark = [pytest.mark.shared, *(needs_shared("broad", f"{t}.csv.gz") for t in TRIALS)]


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
def trials() -> list[tuple[np.ndarray, ...]]:
    return [_load(t) for t in TRIALS]


def test_forward_and_offline_on_broad(trials: list[tuple[np.ndarray, ...]]) -> None:
    fwd, off = [], []
    for acc, gyr, mag, q_ref, mv in trials:
        fwd.append(broad_rmse(run_ahrs(acc, gyr, mag, FS), q_ref, mv))
        off.append(broad_rmse(run_ahrs(acc, gyr, mag, FS, offline=True), q_ref, mv))
    f, o = np.mean(fwd, axis=0), np.mean(off, axis=0)
    assert f[0] < 0.95  # measured 0.885
    assert f[2] < 0.45  # inclination, measured 0.40
    assert o[0] < 0.60  # measured 0.515
    assert o[0] < 0.7 * f[0]


def test_forward_beats_vqf_on_these_trials(trials: list[tuple[np.ndarray, ...]]) -> None:
    vqf = pytest.importorskip("vqf", reason="vqf (bench extra) not installed")
    ours, theirs = [], []
    for acc, gyr, mag, q_ref, mv in trials:
        ours.append(broad_rmse(run_ahrs(acc, gyr, mag, FS), q_ref, mv)[0])
        out = vqf.VQF(1.0 / FS).updateBatch(gyr, acc, mag)
        theirs.append(broad_rmse(out["quat9D"], q_ref, mv)[0])
    assert np.mean(theirs) == pytest.approx(1.185, abs=0.02)  # VQF 9D default, as published
    assert np.mean(ours) < np.mean(theirs) - 0.1
