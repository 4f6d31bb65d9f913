"""The Allan fit of a simulated static log recovers the injected N, B and K.

This closes the loop between the simulator (imulab.sim) and the noise fit (imulab.core.noise):
the simulator injects white noise N, bias instability B (the Gauss-Markov sum) and rate random
walk K with known values; ``fit_noise`` on ``allan_deviation`` of the log must find each.

Confidence: each fitted term comes with ``NoiseParameters.relative_error``, its 1-sigma relative
uncertainty read from the Allan statistics where the term is best determined. The tests hold
every recovered N, B and K within 3 of those sigmas of the injected value (measured over 6 seeds
x 3 presets x 2 sensors x 3 axes with this record length: rms z 0.93 (N), 0.78 (B), 0.76 (K),
largest |z| 2.65), and within a loose absolute bound as well (1 %, 15 %, 60 %).

Logs: 10 h at 10 Hz (360,000 samples) so that the +1/2 slope shows for a decade. Quantization is
switched off here: at 10 Hz the phone's and the ADIS16405's output step is larger than their
noise, the rounding error is then not white and no 5-term model describes it (test_simulate
checks quantization at 50 Hz, where it is white). The ADIS16405's K crosses its bias floor late
(near 450 s on the gyro, 1,150 s on the accelerometer): in that Monte Carlo the fit reported K in
32 and 27 of 36 such logs and "not significant" otherwise, so for it K may be None with a
reason, never a wrong value.
"""

from __future__ import annotations

import dataclasses

import pytest

from imulab.core import allan, noise
from imulab.sim import get_preset, simulate

TOLERANCE = {"white": 0.01, "bias_instability": 0.15, "random_walk": 0.60}


@pytest.mark.parametrize(
    ("preset", "seed"), [("phone", 0), ("mpu6050", 1), ("adis16405", 2), ("mpu6050", 3)]
)
def test_fit_recovers_injected_n_b_k(preset: str, seed: int) -> None:
    model = get_preset(preset)
    model = dataclasses.replace(
        model,
        acc=dataclasses.replace(model.acc, quantization=0.0),
        gyr=dataclasses.replace(model.gyr, quantization=0.0),
    )
    fs = 10.0
    sim = simulate(36_000.0, fs, "static", model, seed=seed)
    for sensor in ("gyr", "acc"):
        fitted = noise.fit_noise(allan.allan_deviation(getattr(sim.log, sensor), fs))
        for term, tolerance in TOLERANCE.items():
            truth = sim.params[sensor][term]
            for axis, value in enumerate(fitted.axis(term)):
                where = f"{preset} seed {seed} {sensor}[{axis}] {term}"
                reason = fitted.reasons[term][axis]
                if value is None and preset == "adis16405":
                    assert term == "random_walk" and reason, where
                    continue
                assert value is not None, f"{where}: {reason}"
                sigma = fitted.relative_error[term][axis]
                assert sigma is not None and 0.0 < sigma < tolerance, f"{where}: sigma {sigma}"
                z = (value / truth - 1.0) / sigma
                assert abs(z) <= 3.0, f"{where}: {value / truth - 1:+.2%} is {z:+.1f} sigma"
                assert abs(value / truth - 1.0) <= tolerance, f"{where}: {value / truth - 1:+.2%}"
        assert all(q is None for q in fitted.axis("quantization")), f"{preset} {sensor}: Q"
