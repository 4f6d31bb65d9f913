"""The noise fit's reported 1-sigma uncertainty is calibrated from both sides.

A reduced scripts/noise_fit_calibration.py: simulated 10 h static logs at 10 Hz whose white
noise N, bias instability B and random walk K are known (three sensor presets, four seeds,
quantization off as in tests/sim/test_allan_fit.py). For each fitted value z = (fit / truth - 1)
/ relative_error; a calibrated uncertainty gives rms z near 1. The band 0.6..1.25 holds what was
measured (rms z 0.89 / 0.75 / 0.76 for N / B / K on these seeds) and fails an uncertainty twice
too large (rms z about 0.4) or half as large (about 1.5 and more).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from imulab.core.allan import allan_deviation
from imulab.core.noise import fit_noise
from imulab.sim import get_preset, simulate

TERMS = ("white", "bias_instability", "random_walk")
PRESETS = ("mpu6050", "phone", "adis16405")
SEEDS = range(4)
RMS_Z_BAND = (0.6, 1.25)


def _without_quantization(preset: str):
    model = get_preset(preset)
    return dataclasses.replace(
        model,
        acc=dataclasses.replace(model.acc, quantization=0.0),
        gyr=dataclasses.replace(model.gyr, quantization=0.0),
    )


@pytest.fixture(scope="module")
def z_scores() -> dict[str, np.ndarray]:
    """term -> (n_fits,) z of every fitted axis of every log (dimensionless)."""
    z: dict[str, list[float]] = {t: [] for t in TERMS}
    for preset in PRESETS:
        model = _without_quantization(preset)
        for seed in SEEDS:
            sim = simulate(36_000.0, 10.0, "static", model, seed=seed)
            for sensor in ("gyr", "acc"):
                fit = fit_noise(allan_deviation(getattr(sim.log, sensor), 10.0))
                for term in TERMS:
                    truth = sim.params[sensor][term]
                    for value, sigma in zip(fit.axis(term), fit.relative_error[term], strict=True):
                        if value is not None and sigma and truth:
                            z[term].append((value / truth - 1.0) / sigma)
    return {t: np.asarray(v) for t, v in z.items()}


@pytest.mark.parametrize("term", TERMS)
def test_rms_z_within_the_band(z_scores: dict[str, np.ndarray], term: str) -> None:
    z = z_scores[term]
    assert z.size >= 60  # nearly every axis of the 24 logs has the term identified
    rms = float(np.sqrt(np.mean(z**2)))
    assert RMS_Z_BAND[0] < rms < RMS_Z_BAND[1], f"{term}: rms z {rms:.2f}"
    assert np.mean(np.abs(z) < 3.0) > 0.95
