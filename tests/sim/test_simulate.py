"""simulate() and demo_log(): determinism, the log's contract, bad input, the noise it injects."""

from __future__ import annotations

import json

import numpy as np
import pytest

import imulab
from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.sim import PRESETS, PROFILES, demo_log, get_preset, simulate
from imulab.sim.sensor import model_avar

ARRAYS = ("t", "acc", "gyr", "mag", "q_ref", "movement")


def _truth_arrays(sim: imulab.sim.Simulation) -> list[np.ndarray]:
    t = sim.truth
    return [t.q, t.gyr, t.acc, t.mag, t.gyr_bias, t.acc_bias, t.mag_bias, t.velocity, t.position]


@pytest.mark.parametrize("sensor", ["mpu6050", "phone", "adis16405"])
def test_same_seed_same_bytes_and_different_seed_differs(sensor: str) -> None:
    a = simulate(20.0, 200.0, "auv", sensor, seed=7)
    b = simulate(20.0, 200.0, "auv", sensor, seed=7)
    c = simulate(20.0, 200.0, "auv", sensor, seed=8)
    for name in ARRAYS:
        assert getattr(a.log, name).tobytes() == getattr(b.log, name).tobytes(), name
    for x, y in zip(_truth_arrays(a), _truth_arrays(b), strict=True):
        assert x.tobytes() == y.tobytes()
    assert json.dumps(a.params) == json.dumps(b.params)
    for name in ("acc", "gyr", "mag"):
        assert not np.array_equal(getattr(a.log, name), getattr(c.log, name)), name
    np.testing.assert_array_equal(a.log.q_ref, c.log.q_ref)  # same motion, other noise


@pytest.mark.parametrize("profile", list(PROFILES))
def test_log_contract(profile: str) -> None:
    sim = simulate(12.0, 50.0, profile, "mpu6050", seed=3)
    log = sim.log
    assert isinstance(log, ImuLog) and log.n == 600 and log.rate == 50.0
    assert log.source == f"simulated:{profile}/mpu6050/seed=3"
    assert log.units == {"t": "s", "acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}
    assert log.t[0] == 0.0 and np.all(np.diff(log.t) > 0)
    for name in ("acc", "gyr", "mag"):
        arr = getattr(log, name)
        assert arr.shape == (600, 3) and arr.dtype == np.float64 and np.isfinite(arr).all()
    assert log.q_ref is sim.truth.q and log.movement is not None and log.movement.dtype == bool
    assert log.movement.any() == (profile != "static")
    text = json.dumps(sim.params)  # JSON-serializable as promised
    params = json.loads(text)
    assert params["gyr"]["white"] == get_preset("mpu6050").gyr.white
    assert params["gyr"]["units"]["random_walk"] == "rad/s^2/sqrt(Hz)"
    # the log is C truth + bias (the device constants and bias series the truth records) plus
    # white noise of sigma N_eff sqrt(fs) (1800 samples: 6 % is 3.5 standard errors)
    for name in ("acc", "gyr", "mag"):
        p = params[name]
        c = (np.eye(3) + np.array(p["misalignment"])) @ np.diag(1.0 + np.array(p["scale"]))
        true = getattr(sim.truth, name) + (sim.truth.mag_disturbance if name == "mag" else 0.0)
        resid = getattr(log, name) - true @ c.T - getattr(sim.truth, f"{name}_bias")
        np.testing.assert_allclose(resid.std(), p["white_effective"] * np.sqrt(50.0), rtol=0.06)


def test_public_api_exports_simulate() -> None:
    assert imulab.simulate is simulate
    assert set(PRESETS) == {"phone", "mpu6050", "adis16405", "ideal"}
    assert set(PROFILES) == {
        "static",
        "slow-rotation",
        "fast-rotation",
        "vehicle",
        "auv",
        "fast-rotation-breaks",
        "vibration",
        "tapping",
    }


@pytest.mark.parametrize(
    ("kwargs", "words"),
    [
        ({"duration": 0.0}, ["duration"]),
        ({"duration": -5.0}, ["duration"]),
        ({"duration": float("nan")}, ["duration"]),
        ({"rate": 0.0}, ["rate"]),
        ({"profile": "helicopter"}, ["profile", "helicopter", "auv"]),
        ({"sensor": "bno055"}, ["preset", "bno055", "mpu6050"]),
        ({"seed": -1}, ["seed"]),
        ({"dip_deg": 95.0}, ["dip"]),
        ({"field_ut": -1.0}, ["field"]),
        ({"duration": 0.001, "rate": 100.0}, ["samples"]),
    ],
)
def test_bad_arguments_raise_input_error(kwargs: dict[str, object], words: list[str]) -> None:
    with pytest.raises(InputError) as info:
        simulate(**kwargs)  # type: ignore[arg-type]
    message = str(info.value)
    assert "\n" not in message
    for word in words:
        assert word in message, message


def test_demo_log_is_the_cached_auv_log() -> None:
    log = demo_log()
    assert log is demo_log()  # cached
    assert log.n == 18_000 and log.rate == 100.0 and log.duration == pytest.approx(179.99)
    assert log.source is not None and log.source.startswith("simulated:auv/mpu6050/seed=")
    assert log.q_ref is not None and log.mag is not None and log.movement is not None
    assert log.movement.mean() > 0.8
    with pytest.raises(ValueError):
        log.gyr[0, 0] = 1.0  # shared by every caller: read-only
    seed = int(log.source.rsplit("=", 1)[1])
    again = simulate(180.0, 100.0, "auv", "mpu6050", seed=seed).log
    assert again.gyr.tobytes() == log.gyr.tobytes()


@pytest.mark.parametrize("sensor", ["phone", "mpu6050", "adis16405"])
def test_static_adev_follows_the_injected_model(sensor: str) -> None:
    # Numpy overlapping ADEV of a 30 min static log at 50 Hz against the closed-form model of
    # the injected noise (white with quantization, exact Gauss-Markov sum, random walk), pooled
    # over the 3 axes, up to tau = 20 s (about 270 independent clusters: 15 % is 3 sigma).
    fs = 50.0
    sim = simulate(1800.0, fs, "static", sensor, seed=21)
    for name in ("gyr", "acc"):
        y = getattr(sim.log, name)
        x = np.concatenate((np.zeros((1, 3)), np.cumsum(y - y.mean(axis=0), axis=0))) / fs
        m = np.array([1, 2, 4, 16, 64, 256, 1024])
        avar = np.array([np.mean((x[2 * k :] - 2 * x[k:-k] + x[: -2 * k]) ** 2) for k in m])
        adev = np.sqrt(avar / (2.0 * (m / fs) ** 2))
        model = np.sqrt(model_avar(m / fs, getattr(get_preset(sensor), name), fs))
        np.testing.assert_allclose(adev, model, rtol=0.15, err_msg=f"{sensor} {name}")
        # the short-tau end is white noise with quantization, known to 1 %
        np.testing.assert_allclose(adev[:3], model[:3], rtol=0.01, err_msg=f"{sensor} {name}")
