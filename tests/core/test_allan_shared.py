"""Overlapping Allan deviation against published results in the shared reference data (Stable32,
NIST SP 1065, the avar R package on the ADIS16405 recording). Skipped when the data folder is
absent (a failure under IMULAB_REQUIRE_SHARED=1)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from shareddata import needs_shared, shared_file, shared_path

from imulab.core.allan import allan_deviation

REF = shared_path("allan_reference")
pytestmark = [pytest.mark.shared, needs_shared("allan_reference")]


def stable32_table(name: str) -> np.ndarray:
    """Stable32 output: columns AF, Tau, #, Alpha, Min Sigma, Sigma, Max Sigma."""
    return np.loadtxt(REF / name, comments="#")


def test_phase_dat_oadev_octave_vs_stable32() -> None:
    # Stable32 1.60, PHASE.DAT (1001 phase points), overlapping Allan, octave taus, 68.3 %.
    x = np.loadtxt(REF / "PHASE.DAT", comments="#")
    ref = stable32_table("phase_dat_oadev_octave.txt")
    r = allan_deviation(x, 1.0, taus="octave", data_type="phase")
    k = ref.shape[0]  # Stable32 stops its octave list at N/4; imulab goes on to (N - 1)/2
    np.testing.assert_array_equal(r.m[:k], ref[:, 0])
    np.testing.assert_array_equal(r.n_terms[:k], ref[:, 2])  # sigma printed to 5 digits
    np.testing.assert_allclose(r.adev[:k], ref[:, 5], rtol=1e-4)
    np.testing.assert_array_equal(r.alpha[:k], ref[:, 3])
    np.testing.assert_allclose(r.lo[:k], ref[:, 4], rtol=1e-3)
    np.testing.assert_allclose(r.hi[:k], ref[:, 6], rtol=1e-3)
    # the edf quoted in docs/algorithms.md ("Allan deviation") for this file
    np.testing.assert_allclose(r.edf[[0, 3, 7]], [782.03, 165.99, 9.551], rtol=2e-5)


def test_phase_dat_oadev_every_tau_vs_stable32() -> None:
    x = np.loadtxt(REF / "PHASE.DAT", comments="#")
    ref = stable32_table("phase_dat_oadev.txt")
    r = allan_deviation(x, 1.0, taus=ref[:, 1], data_type="phase")
    np.testing.assert_array_equal(r.n_terms, ref[:, 2])
    np.testing.assert_allclose(r.adev, ref[:, 5], rtol=1e-4)


def test_nbs14_1000_file_matches_its_recurrence_and_sp1065() -> None:
    y = np.loadtxt(REF / "nbs14_1000_freq.txt", comments="#")
    r = allan_deviation(y, 1.0, taus=[1.0, 10.0, 100.0])
    np.testing.assert_allclose(r.adev, [2.922319e-01, 9.159953e-02, 3.241343e-02], rtol=1e-6)


def test_ocxo_oadev_octave_vs_stable32() -> None:
    # 19,982 points of a 10 MHz OCXO. The text file here carries the frequency with 7 decimals
    # (1e-14 fractional), not the exact file Stable32 read: allantools 2024.6 oadev on it
    # differs from Stable32's sigma by the same up to 1.24e-3 as we do (measured), so sigma is
    # compared to 1.5e-3 and to allantools' value to 1e-6.
    f = np.loadtxt(REF / "ocxo_frequency.txt.gz")
    y = (f - 1e7) / 1e7
    ref = stable32_table("ocxo_oadev_octave.txt")
    r = allan_deviation(y, 1.0, taus="octave")
    k = ref.shape[0]
    np.testing.assert_array_equal(r.n_terms[:k], ref[:, 2])
    np.testing.assert_allclose(r.adev[:k], ref[:, 5], rtol=1.5e-3)
    # Stable32's noise type where >= 30 decimated points remain (m <= 512); beyond it Stable32
    # switches to another identification, while we carry the last lag-1 ACF result over.
    ident = ref[:, 0] <= 512
    np.testing.assert_array_equal(r.alpha[:k][ident], ref[ident, 3])
    # bounds: the same relative width as Stable32's (the sigma offset above cancels)
    np.testing.assert_allclose(
        (r.lo / r.adev)[:k][ident], (ref[:, 4] / ref[:, 5])[ident], rtol=1e-3
    )
    np.testing.assert_allclose(
        (r.hi / r.adev)[:k][ident], (ref[:, 6] / ref[:, 5])[ident], rtol=1e-3
    )


def test_ocxo_matches_allantools() -> None:
    allantools = pytest.importorskip("allantools")
    f = np.loadtxt(REF / "ocxo_frequency.txt.gz")
    y = (f - 1e7) / 1e7
    r = allan_deviation(y, 1.0, taus="octave")
    _, dev, _, n = allantools.oadev(y, rate=1.0, data_type="freq", taus=r.tau)
    np.testing.assert_allclose(r.adev, dev, rtol=1e-6)
    np.testing.assert_array_equal(r.n_terms, n)


@pytest.fixture(scope="module")
def adis() -> pd.DataFrame:
    return pd.read_csv(shared_file("adis16405", "adis_16405_imu1_full.csv.gz"))


def test_adis16405_published_overlapping_adev(adis: pd.DataFrame) -> None:
    # avar R package (SMAC-Group): maximal-overlap ADEV of the 10,000 s ADIS16405 recording at
    # tau = 0.02 * 2^k s, k = 0..17 (README: reproduced to a relative 1e-5).
    ref = pd.read_csv(shared_file("adis16405", "adis_av_imu1_adev_SI.csv"))
    cols = ["gyr_x", "gyr_y", "gyr_z", "acc_x", "acc_y", "acc_z"]
    y = np.ascontiguousarray(adis[cols].to_numpy(dtype=np.float64))
    r = allan_deviation(y, 100.0, taus=ref["tau_s"].to_numpy())
    published = ref[[f"adev_{c}_{'rad_s' if c[0] == 'g' else 'm_s2'}" for c in cols]].to_numpy()
    np.testing.assert_allclose(r.tau, ref["tau_s"].to_numpy(), rtol=1e-12)
    np.testing.assert_allclose(r.adev, published, rtol=2e-5)


def test_adis16405_gyro_noise_terms_near_the_datasheet(adis: pd.DataFrame) -> None:
    # ADIS16405 datasheet (Analog Devices, rev. B): angle random walk 2.0 deg/sqrt(h) typical,
    # in-run bias stability 0.007 deg/s = 25.2 deg/h typical. Typical figures of one part are
    # not a precise oracle, so the check is a factor of 2: it catches the unit mistakes users
    # meet (a factor 60 or 3600, a discrete sigma for a density), not the fit's precision.
    from imulab.core.noise import arw_deg_per_sqrt_h, bias_deg_per_h, fit_noise

    y = np.ascontiguousarray(adis[["gyr_x", "gyr_y", "gyr_z"]].to_numpy(dtype=np.float64))
    p = fit_noise(allan_deviation(y, 100.0))
    arw = arw_deg_per_sqrt_h(p.white)
    assert isinstance(arw, tuple) and all(v is not None and 1.0 < v < 4.0 for v in arw)
    bias = [v for v in bias_deg_per_h(p.axis("bias_instability")) or () if v is not None]
    assert bias and all(12.6 < v < 50.4 for v in bias)
