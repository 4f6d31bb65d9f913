"""resolve_tuning: the one place a sensor's q, r, p0 come from, and filter_log follows it."""

from __future__ import annotations

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from imulab.core.kalman import (
    filter_log,
    kalman_filter,
    lambda_for_cutoff,
    noise_model_tuning,
    resolve_tuning,
    steady_state,
    thesis_tuning,
)
from imulab.core.log import ImuLog
from imulab.errors import InputError


def _log(n: int = 6000, fs: float = 100.0) -> ImuLog:
    rng = np.random.default_rng(11)
    t = np.arange(n) / fs
    slow = np.column_stack([np.sin(0.5 * t), np.cos(0.3 * t), 0.2 * np.sin(0.1 * t)])
    return ImuLog(
        t=t,
        acc=slow + [0.0, 0.0, 9.81] + 0.02 * rng.standard_normal((n, 3)),
        gyr=0.1 * slow + 0.005 * rng.standard_normal((n, 3)),
        mag=20.0 * slow + 0.3 * rng.standard_normal((n, 3)),
        q_ref=None,
        rate=fs,
    )


def test_thesis_preset_with_a_cutoff_override_is_the_closed_form() -> None:
    log = _log()
    got = resolve_tuning(log, "thesis", {"gyr": {"cutoff_hz": 5.0}})
    own = thesis_tuning(log.gyr, log.rate, "gyr")
    r = np.diag(own.r)
    assert_array_equal(got["gyr"].r, r)
    assert_array_equal(got["gyr"].p0, np.diag(own.p0))
    assert_allclose(got["gyr"].q, lambda_for_cutoff(5.0, log.rate) * r, rtol=1e-15)
    assert_allclose(got["gyr"].cutoff_hz, 5.0, rtol=1e-9)  # the steady state gives it back
    assert_array_equal(got["acc"].q, np.diag(thesis_tuning(log.acc, log.rate, "acc").q))


def test_noise_model_preset_uses_its_default_cutoff_and_p0_is_r() -> None:
    log = _log()
    got = resolve_tuning(log, "noise-model")["acc"]
    r = np.diag(noise_model_tuning(log.acc, log.rate).r)
    assert_array_equal(got.r, r)
    assert_array_equal(got.p0, r)
    assert_allclose(got.cutoff_hz, min(20.0, log.rate / 4), rtol=1e-9)
    k, lag, _ = steady_state(got.q, got.r, log.rate)
    assert_array_equal(got.k_ss, k)
    assert_array_equal(got.lag_samples, lag)


def test_per_sensor_presets_none_values_and_disabled_sensors() -> None:
    log = _log()
    got = resolve_tuning(
        log,
        "thesis",
        {
            "acc": {"preset": "none", "r": 0.01, "q": 1e-5},
            "gyr": {"enabled": False},
            "mag": {"preset": "noise-model", "q": None, "cutoff_hz": None},
        },
    )
    assert got["acc"].preset == "none"
    assert_array_equal(got["acc"].q, [1e-5] * 3)
    assert got["gyr"] is None
    assert got["mag"].preset == "noise-model"
    assert resolve_tuning(log, "none")["acc"] is None  # "none" without r: unfiltered


@pytest.mark.parametrize(
    "preset,overrides,cutoff",
    [
        ("thesis", None, None),
        ("thesis", {"gyr": {"cutoff_hz": 3.0}, "acc": {"r": [0.1, 0.2, 0.3]}}, None),
        ("noise-model", {"mag": {"enabled": False}}, 7.0),
        ("none", {"acc": {"r": 0.04, "cutoff_hz": 2.0}}, None),
        ("thesis", {"mag": {"preset": "noise-model"}, "acc": {"preset": "none"}}, None),
    ],
)
def test_filter_log_filters_with_exactly_the_resolved_tuning(preset, overrides, cutoff) -> None:
    log = _log()
    tunings = resolve_tuning(log, preset, overrides, cutoff)
    run = filter_log(log, preset=preset, overrides=overrides, cutoff_hz=cutoff)
    for sensor, tun in tunings.items():
        params = run.params[sensor]
        assert params["enabled"] is (tun is not None)
        if tun is None:
            assert run.log.sensor(sensor) is log.sensor(sensor)
            continue
        assert params["preset"] == tun.preset
        assert_array_equal(params["q"], tun.q)
        assert_array_equal(params["r"], tun.r)
        assert_array_equal(params["p0"], tun.p0)
        expected = kalman_filter(log.sensor(sensor), log.rate, tun.q, tun.r, p0=tun.p0).x
        assert_array_equal(run.log.sensor(sensor), expected)


def test_bad_overrides_name_the_problem() -> None:
    log = _log()
    with pytest.raises(InputError, match="not both"):
        resolve_tuning(log, "thesis", {"acc": {"q": 1.0, "cutoff_hz": 2.0}})
    with pytest.raises(InputError, match="unknown keys"):
        resolve_tuning(log, "thesis", {"acc": {"gain": 1.0}})
    with pytest.raises(InputError, match="preset"):
        resolve_tuning(log, "thesis", {"acc": {"preset": "best-for-attitude"}})
    with pytest.raises(InputError, match="unknown sensor"):
        resolve_tuning(log, "thesis", {"baro": {"r": 1.0}})
