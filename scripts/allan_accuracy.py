"""Allan deviation accuracy against the published references in the shared data
(IMULAB_SHARED_DATA; the table in its README): worst relative error of imulab.allan_deviation
per reference, with the tolerance the tests in tests/core/test_allan_shared.py hold it to.

    python scripts/allan_accuracy.py          (needs IMULAB_SHARED_DATA)
"""

from __future__ import annotations

import sys

import numpy as np
import pandas as pd

from imulab.core.allan import allan_deviation
from imulab.resources import shared_data_dir


def worst(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.max(np.abs(np.asarray(a) / np.asarray(b) - 1.0)))


def main() -> int:
    data = shared_data_dir()
    if data is None:
        print("shared data not found: set IMULAB_SHARED_DATA", file=sys.stderr)
        return 2
    ref_dir, rows = data / "allan_reference", []

    x = np.loadtxt(ref_dir / "PHASE.DAT", comments="#")
    ref = np.loadtxt(ref_dir / "phase_dat_oadev_octave.txt", comments="#")
    r = allan_deviation(x, 1.0, taus="octave", data_type="phase")
    k = ref.shape[0]
    same_n = bool(np.array_equal(r.n_terms[:k], ref[:, 2]))
    rows.append(
        (
            "PHASE.DAT OADEV octave vs Stable32",
            worst(r.adev[:k], ref[:, 5]),
            "1e-4",
            f"n exact: {same_n}; edf {r.edf[0]:.2f} / {r.edf[3]:.2f} / {r.edf[7]:.3f}",
        )
    )
    bounds = max(worst(r.lo[:k], ref[:, 4]), worst(r.hi[:k], ref[:, 6]))
    rows.append(("PHASE.DAT 68.3 % bounds vs Stable32", bounds, "1e-3", "Greenhall-Riley edf"))

    ref = np.loadtxt(ref_dir / "phase_dat_oadev.txt", comments="#")
    r = allan_deviation(x, 1.0, taus=ref[:, 1], data_type="phase")
    rows.append(
        (
            "PHASE.DAT OADEV every tau vs Stable32",
            worst(r.adev, ref[:, 5]),
            "1e-4",
            f"{ref.shape[0]} taus, n exact: {bool(np.array_equal(r.n_terms, ref[:, 2]))}",
        )
    )

    nbs9 = np.array([892, 809, 823, 798, 671, 644, 883, 903, 677], dtype=float)
    r = allan_deviation(nbs9, 1.0, taus=[1.0, 2.0])
    rows.append(
        (
            "NBS14 9-point OADEV (NIST SP 1065)",
            worst(r.adev, [91.22945, 85.95287]),
            "1e-6",
            "taus 1, 2",
        )
    )
    y = np.loadtxt(ref_dir / "nbs14_1000_freq.txt", comments="#")
    r = allan_deviation(y, 1.0, taus=[1.0, 10.0, 100.0])
    rows.append(
        (
            "NBS14 1000-point OADEV (NIST SP 1065)",
            worst(r.adev, [2.922319e-01, 9.159953e-02, 3.241343e-02]),
            "1e-6",
            "taus 1, 10, 100",
        )
    )

    adis = data / "adis16405"
    ref = pd.read_csv(adis / "adis_av_imu1_adev_SI.csv")
    cols = ["gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z"]
    log = pd.read_csv(adis / "adis_16405_imu1_full.csv.gz")
    r = allan_deviation(
        np.ascontiguousarray(log[cols].to_numpy(float)), 100.0, taus=ref["tau_s"].to_numpy()
    )
    pub = ref[[f"adev_{c}_{'rad_s' if c[0] == 'g' else 'm_s2'}" for c in cols]].to_numpy()
    rows.append(
        ("ADIS16405 10,000 s, avar R package", worst(r.adev, pub), "2e-5", "18 taus x 6 axes")
    )

    print(f"{'reference':<40} {'worst rel. error':>16}  {'tolerance':>9}  note")
    for name, err, tol, note in rows:
        print(f"{name:<40} {err:>16.2e}  {tol:>9}  {note}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
