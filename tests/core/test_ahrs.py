"""Tests of imulab.core.ahrs (the modern estimator) on logs generated here.

Oracles: the truth the log was generated from (orientation integrated in numpy with the exact
per-sample exponential), closed forms (a constant rotation, gravity at rest), the injected gyro
bias, and the C defaults read back through the binding.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from imulab.core.ahrs import (
    AhrsParams,
    default_params_from_core,
    estimate_mag_delay,
    params_from_noise,
    run_ahrs,
    run_ahrs_full,
)
from imulab.errors import InputError

G = 9.81
M_EARTH = np.array([0.0, 20.0, -40.0])  # uT, ENU: north and down


def qmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    aw, ax, ay, az = np.moveaxis(a, -1, 0)
    bw, bx, by, bz = np.moveaxis(b, -1, 0)
    return np.stack(
        (
            aw * bw - ax * bx - ay * by - az * bz,
            aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
        ),
        axis=-1,
    )


def qconj(q: np.ndarray) -> np.ndarray:
    return q * np.array([1.0, -1.0, -1.0, -1.0])


def rotate_inv(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Earth -> sensor: conj(q) * v * q for (n, 4) q and (n, 3) or (3,) v."""
    v = np.broadcast_to(v, q[:, 1:].shape)
    vq = np.concatenate([np.zeros((len(q), 1)), v], axis=1)
    return qmul(qmul(qconj(q), vq), q)[:, 1:]


def integrate(omega: np.ndarray, fs: float, q0: np.ndarray | None = None) -> np.ndarray:
    """Truth: q_k = q_{k-1} * exp(omega_k / (2 fs)), q_0 = q0 (omega_0 unused)."""
    n = len(omega)
    q = np.empty((n, 4))
    q[0] = q0 if q0 is not None else [1.0, 0.0, 0.0, 0.0]
    ang = np.linalg.norm(omega, axis=1) / fs
    axis = omega / np.where(ang > 0, ang * fs, 1.0)[:, None]
    dq = np.concatenate([np.cos(ang / 2)[:, None], np.sin(ang / 2)[:, None] * axis], axis=1)
    w, x, y, z = (float(v) for v in q[0])
    for k, (bw, bx, by, bz) in enumerate(dq.tolist()[1:], start=1):  # plain floats: fast
        w, x, y, z = (
            w * bw - x * bx - y * by - z * bz,
            w * bx + x * bw + y * bz - z * by,
            w * by - x * bz + y * bw + z * bx,
            w * bz + x * by - y * bx + z * bw,
        )
        q[k] = (w, x, y, z)
    return q


def synth(q: np.ndarray, omega: np.ndarray, lin_acc: np.ndarray | None = None):
    """Ideal acc (specific force), gyr, mag of a sensor with orientation q."""
    up = np.array([0.0, 0.0, G])
    f_earth = up if lin_acc is None else up + lin_acc
    acc = rotate_inv(q, f_earth)
    mag = rotate_inv(q, M_EARTH)
    return np.ascontiguousarray(acc), np.ascontiguousarray(omega), np.ascontiguousarray(mag)


def errors_deg(q_est: np.ndarray, q_ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """BROAD's heading and inclination errors (deg) of q_est * conj(q_ref).

    Written with atan2 (2 acos(sqrt(w^2 + z^2)) loses precision near zero): cos(incl / 2) =
    sqrt(w^2 + z^2), sin(incl / 2) = sqrt(x^2 + y^2).
    """
    e = qmul(q_est, qconj(q_ref))
    w, x, y, z = e.T
    heading = 2 * np.arctan2(np.abs(z), np.abs(w))
    incl = 2 * np.arctan2(np.hypot(x, y), np.hypot(w, z))
    return np.degrees(heading), np.degrees(incl)


def yaw_deg(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q.T
    return np.degrees(np.arctan2(2 * (w * z + x * y), 1 - 2 * (y**2 + z**2)))


def wobble(fs: float, duration: float, amp: float = 0.8, seed: int = 1) -> np.ndarray:
    """Body rates (rad/s) of a smooth multi-axis motion, after 5 s of rest."""
    t = np.arange(int(duration * fs)) / fs
    rng = np.random.default_rng(seed)
    freqs = rng.uniform(0.1, 0.5, (3, 3))
    phases = rng.uniform(0, 2 * np.pi, (3, 3))
    om = np.zeros((len(t), 3))
    for i in range(3):
        for j in range(3):
            om[:, i] += amp / 3 * np.sin(2 * np.pi * freqs[i, j] * t + phases[i, j])
    om[t < 5.0] = 0.0
    return om


def test_params_match_c_defaults() -> None:
    c = default_params_from_core()
    py = AhrsParams().as_dict()
    assert set(c) == set(py)
    for k in py:
        assert py[k] == pytest.approx(c[k], rel=1e-15, abs=0.0), k


@pytest.mark.parametrize("tilt_deg", [0.0, 35.0])
@pytest.mark.parametrize("offline", [False, True])
def test_static_gravity_aligned_and_bias(tilt_deg: float, offline: bool) -> None:
    fs, n = 200.0, 12000
    rng = np.random.default_rng(3)
    p = AhrsParams()
    h = math.radians(tilt_deg) / 2
    q_true = np.tile([math.cos(h), math.sin(h) * 0.6, math.sin(h) * 0.8, 0.0], (n, 1))
    acc, _, mag = synth(q_true, np.zeros((n, 3)))
    bias = np.array([0.012, -0.02, 0.017])  # rad/s, about 1 deg/s
    gyr = bias + p.gyr_noise * math.sqrt(fs) * rng.standard_normal((n, 3))
    acc = acc + p.acc_noise * math.sqrt(fs) * rng.standard_normal((n, 3))
    r = run_ahrs_full(acc, gyr, mag, fs, offline=offline)
    _, incl = errors_deg(r.q, q_true)
    assert incl[int(4 * fs) :].max() < 0.1
    # 55 s of rest averaged: bias std N / sqrt(55 s) ~ 1.2e-5 rad/s
    np.testing.assert_allclose(r.bias[-1], bias, rtol=0, atol=1e-4)
    assert r.rest[-1000:].all()


def test_constant_rotation_integrates_exactly() -> None:
    fs, n = 100.0, 1000
    omega = np.zeros((n, 3))
    omega[1:] = [0.3, -0.4, 1.2]  # rad/s about a fixed axis
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega)
    for m in (mag, None):
        q = run_ahrs(acc, gyr, m, fs)
        heading, incl = errors_deg(q, q_true)
        assert heading.max() < 1e-6 and incl.max() < 1e-6
    # closed form at the end: angle |omega| (n - 1) / fs about the fixed axis
    w = np.linalg.norm(omega[1])
    ang = w * (n - 1) / fs
    q_end = np.r_[math.cos(ang / 2), math.sin(ang / 2) * omega[1] / w]
    assert abs(abs(np.dot(q[-1], q_end)) - 1.0) < 1e-12


@pytest.mark.parametrize("with_mag", [True, False])
def test_yaw_90_deg_is_positive_enu(with_mag: bool) -> None:
    fs, n = 100.0, 1500
    omega = np.zeros((n, 3))
    k0 = 500  # 90 deg about +z from 5 s to 6 s
    omega[k0 + 1 : k0 + 101, 2] = math.pi / 2
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega)
    q = run_ahrs(acc, gyr, mag if with_mag else None, fs)
    assert abs(yaw_deg(q[k0])[()]) < 1e-6
    assert yaw_deg(q[-1:])[0] == pytest.approx(90.0, abs=1e-6)
    assert yaw_deg(q_true[-1:])[0] == pytest.approx(90.0, abs=1e-9)


def _disturbed_run(params: AhrsParams) -> tuple[np.ndarray, np.ndarray, slice]:
    fs = 100.0
    omega = wobble(fs, 90.0, amp=0.6)
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega)
    win = slice(int(40 * fs), int(55 * fs))  # a magnet beside the sensor for 15 s
    mag = mag.copy()
    mag[win] += rotate_inv(q_true[win], np.array([25.0, -10.0, 15.0]))
    r = run_ahrs_full(acc, gyr, mag, fs, params=params)
    heading, incl = errors_deg(r.q, q_true)
    return heading, incl, win, r.mag_disturbed


def test_mag_disturbance_does_not_tilt_and_is_rejected() -> None:
    heading, incl, win, dist = _disturbed_run(AhrsParams())
    assert incl.max() < 1e-4  # yaw-only correction (roll/pitch only via the slow z-bias feed)
    assert dist[win].mean() > 0.9
    assert heading[win].max() < 0.5
    # without the gate, the same disturbance drags the heading by degrees; the correction itself
    # is a rotation about the vertical (exactly no tilt with the bias feed off) ...
    loose = dataclasses.replace(
        AhrsParams(), mag_norm_th=10.0, mag_dip_th=math.pi, bias_mag=0.0, mag_head_th=0.0
    )
    h2, i2, _, d2 = _disturbed_run(loose)
    assert not d2.any()
    assert h2[win].max() > 5.0
    assert i2.max() < 1e-6
    # ... and with it on, the wrong heading reaches roll/pitch only through the slow z-bias
    _, i3, _, _ = _disturbed_run(dataclasses.replace(loose, bias_mag=1.0))
    assert 1e-6 < i3.max() < 0.1


def test_six_axis_mode() -> None:
    fs = 100.0
    rng = np.random.default_rng(5)
    omega = wobble(fs, 40.0)
    q_true = integrate(omega, fs)
    acc, gyr, _ = synth(q_true, omega)
    acc = acc + 0.02 * rng.standard_normal(acc.shape)
    r = run_ahrs_full(acc, gyr, None, fs)
    heading, incl = errors_deg(r.q, q_true)
    assert incl.max() < 0.2
    assert heading.max() < 0.2  # ideal gyro: heading follows the integration
    assert not r.mag_disturbed.any()


def _incl_rmse(fs: float) -> float:
    rng = np.random.default_rng(11)
    omega = wobble(fs, 60.0)
    t = np.arange(len(omega)) / fs
    lin = np.stack([2.0 * np.sin(2 * np.pi * 0.7 * t), 1.5 * np.cos(2 * np.pi * 1.1 * t), 0 * t], 1)
    lin[t < 5.0] = 0.0
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega, lin)
    p = AhrsParams()
    gyr = gyr + p.gyr_noise * math.sqrt(fs) * rng.standard_normal(gyr.shape)
    acc = acc + p.acc_noise * math.sqrt(fs) * rng.standard_normal(acc.shape)
    q = run_ahrs(acc, gyr, mag, fs)
    _, incl = errors_deg(q, q_true)
    return float(np.sqrt(np.mean(incl**2)))


def test_rate_independence() -> None:
    e100, e400 = _incl_rmse(100.0), _incl_rmse(400.0)
    assert 0.02 < e100 < 1.0  # linear acceleration makes the error measurable, not large
    assert e400 == pytest.approx(e100, rel=0.15)


def test_offline_beats_forward_under_linear_acceleration() -> None:
    fs = 100.0
    omega = wobble(fs, 60.0)
    t = np.arange(len(omega)) / fs
    lin = np.stack([2.0 * np.sin(2 * np.pi * 0.3 * t), 0 * t, 0 * t], 1)
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega, lin)
    gyr = gyr + np.array([0.01, -0.01, 0.005])
    e = {}
    for off in (False, True):
        q = run_ahrs(acc, gyr, mag, fs, offline=off)
        h, i = errors_deg(q, q_true)
        e[off] = float(np.sqrt(np.mean(h[int(10 * fs) :] ** 2 + i[int(10 * fs) :] ** 2)))
    assert e[True] < 0.8 * e[False]


def test_params_from_noise() -> None:
    p = params_from_noise(np.array([0.002, 0.002, 0.003]), 1e-4)
    assert p.gyr_noise == 1e-4
    assert p.acc_noise == pytest.approx(math.sqrt((0.002**2 * 2 + 0.003**2) / 3))
    assert params_from_noise(None, None) == AhrsParams()
    with pytest.raises(InputError, match="gyr_noise"):
        params_from_noise(0.002, -1.0)
    with pytest.raises(InputError, match="acc_noise"):
        params_from_noise([0.1, 0.2], None)


def test_bad_inputs_raise() -> None:
    n = 100
    acc = np.tile([0.0, 0.0, G], (n, 1))
    gyr = np.zeros((n, 3))
    bad = acc.copy()
    bad[17, 1] = np.nan
    with pytest.raises(InputError, match="acc: non-finite value at row 17"):
        run_ahrs(bad, gyr, None, 100.0)
    with pytest.raises(InputError, match=r"gyr: expected shape \(n, 3\)"):
        run_ahrs(acc, gyr[:, :2], None, 100.0)
    with pytest.raises(InputError, match="mag: expected 100 rows"):
        run_ahrs(acc, gyr, acc[:50], 100.0)
    with pytest.raises(InputError, match="fs"):
        run_ahrs(acc, gyr, None, 0.0)
    with pytest.raises(InputError, match="params"):
        run_ahrs(acc, gyr, None, 100.0, params=AhrsParams(tau_acc=-1.0))
    with pytest.raises(InputError, match="at least 2"):
        run_ahrs(acc[:1], gyr[:1], None, 100.0)


def test_mag_delay_is_measured_and_compensated() -> None:
    fs, lag = 200.0, 3  # the magnetometer reads the field of 3 samples ago: 15 ms
    omega = wobble(fs, 60.0, amp=2.0, seed=4)
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega)
    mag = np.ascontiguousarray(np.concatenate([mag[:1].repeat(lag, 0), mag[:-lag]]))
    d = estimate_mag_delay(acc, gyr, mag, fs)
    assert d == pytest.approx(lag / fs, rel=0.1)
    fixed = AhrsParams(mag_delay_auto=0.0)
    h0, _ = errors_deg(run_ahrs(acc, gyr, mag, fs, fixed), q_true)
    h1, _ = errors_deg(run_ahrs(acc, gyr, mag, fs, dataclasses.replace(fixed, mag_delay=d)), q_true)
    rms = lambda h: float(np.sqrt(np.mean(h[int(20 * fs) :] ** 2)))  # noqa: E731
    assert rms(h1) < 0.05 * rms(h0)
    # learnt online (the default): used once identified (after 10 s), then the heading error
    # made before decays with tau_mag
    r2 = run_ahrs_full(acc, gyr, mag, fs)
    h2, _ = errors_deg(r2.q, q_true)
    last = slice(int(50 * fs), None)
    assert np.sqrt(np.mean(h2[last] ** 2)) < 0.3 * np.sqrt(np.mean(h0[last] ** 2))
    assert r2.mag_delay == pytest.approx(d, rel=1e-12)
    # no rotation, nothing to identify
    n = 2000
    still = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    a2, _, m2 = synth(still, np.zeros((n, 3)))
    assert estimate_mag_delay(a2, np.zeros((n, 3)), m2, fs) == 0.0
    # the offline mode uses the first pass's estimate
    r = run_ahrs_full(acc, gyr, mag, fs, offline=True)
    assert r.mag_delay == pytest.approx(d, rel=1e-12)


def test_new_field_is_accepted_after_sustained_rotation() -> None:
    fs = 100.0
    omega = wobble(fs, 150.0, amp=1.2, seed=7)
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega)
    k0 = int(40 * fs)  # from 40 s the field is 40 % stronger (same direction): a new place
    mag = mag.copy()
    mag[k0:] *= 1.4
    r = run_ahrs_full(acc, gyr, mag, fs)
    p = AhrsParams()
    assert not r.mag_disturbed[:k0].any()
    assert r.mag_disturbed[k0 : k0 + int(p.mag_new_time * fs)].all()
    accepted = np.flatnonzero(r.mag_new_field)
    assert accepted.size == 1
    # accepted after mag_new_time s counted while rotating faster than mag_new_min_gyr
    fast = np.linalg.norm(omega, axis=1) >= p.mag_new_min_gyr
    counted = np.cumsum(fast[k0:]) / fs
    expected = k0 + int(np.searchsorted(counted, p.mag_new_time))
    assert abs(accepted[0] - expected) <= 2
    assert not r.mag_disturbed[accepted[0] + 1 :].any()
    heading, incl = errors_deg(r.q, q_true)
    assert heading.max() < 0.5 and incl.max() < 1e-6


def test_rest_thresholds_follow_the_noise_density() -> None:
    fs, n = 200.0, 8000
    rng = np.random.default_rng(8)
    d = AhrsParams()
    gn, an = 4 * d.gyr_noise, 4 * d.acc_noise  # a sensor 4 times noisier than the defaults
    q_true = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))
    acc, _, mag = synth(q_true, np.zeros((n, 3)))
    bias = np.array([-0.01, 0.004, 0.02])
    gyr = bias + gn * math.sqrt(fs) * rng.standard_normal((n, 3))
    acc = acc + an * math.sqrt(fs) * rng.standard_normal((n, 3))
    # the default (quieter) noise model sees this noise as motion
    assert run_ahrs_full(acc, gyr, mag, fs).rest.mean() < 0.05
    r = run_ahrs_full(acc, gyr, mag, fs, params=params_from_noise(an, gn))
    assert r.rest[int(5 * fs) :].all()
    # 38 s of rest: bias std 4 N / sqrt(38 s) ~ 5.7e-5 rad/s
    np.testing.assert_allclose(r.bias[-1], bias, rtol=0, atol=3e-4)


def test_offline_six_axis() -> None:
    fs = 100.0
    omega = wobble(fs, 40.0)
    q_true = integrate(omega, fs)
    acc, gyr, _ = synth(q_true, omega)
    r = run_ahrs_full(acc, gyr, None, fs, offline=True)
    heading, incl = errors_deg(r.q, q_true)
    assert incl.max() < 1e-6 and heading.max() < 1e-6
    assert r.mag_delay == 0.0


def test_bias_converges_in_motion_without_rest() -> None:
    fs = 50.0
    omega = wobble(fs, 300.0, amp=0.6, seed=2)
    omega[: int(5 * fs)] = 0.2  # turning from the first sample: no rest anywhere
    q_true = integrate(omega, fs)
    acc, gyr, mag = synth(q_true, omega)
    rng = np.random.default_rng(9)
    p = AhrsParams()
    bias = np.array([0.01, -0.008, 0.006])
    gyr = gyr + bias + p.gyr_noise * math.sqrt(fs) * rng.standard_normal(gyr.shape)
    acc = acc + p.acc_noise * math.sqrt(fs) * rng.standard_normal(acc.shape)
    r = run_ahrs_full(acc, gyr, mag, fs)
    assert not r.rest.any()
    np.testing.assert_allclose(r.bias[int(200 * fs)], bias, rtol=0, atol=5e-4)
    _, incl = errors_deg(r.q, q_true)
    off = run_ahrs(acc, gyr, mag, fs, dataclasses.replace(p, bias_tau_motion=0.0))
    _, incl_off = errors_deg(off, q_true)
    last = slice(int(200 * fs), None)
    assert np.sqrt(np.mean(incl[last] ** 2)) < 0.2 * np.sqrt(np.mean(incl_off[last] ** 2))


def test_components_beyond_the_c_bound_name_the_row():
    # Regression of a libFuzzer finding (a gyro of -8.7e307 rad/s gave NaN quaternions with OK).
    from imulab.core.ahrs import MAX_ABS_COMPONENT, run_ahrs

    n = 200
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    gyr = np.zeros((n, 3))
    gyr[17, 0] = -8.7e307
    with pytest.raises(InputError, match="gyr: value beyond .* at row 17"):
        run_ahrs(acc, gyr, None, 100.0)
    gyr[17, 0] = MAX_ABS_COMPONENT
    q = run_ahrs(acc, gyr, None, 100.0)
    np.testing.assert_allclose(np.linalg.norm(q, axis=1), 1.0, rtol=1e-9)


def test_tau_mag_offline_changes_only_the_offline_heading() -> None:
    """A slower offline heading gain averages magnetometer noise longer.

    Oracle: with an exact gyro and white noise on the field (no bias learning), the heading
    error of a first-order heading filter has a variance proportional to its gain, so
    tau_mag_offline = 4 tau_mag should halve the offline heading RMSE (measured over three noise
    seeds of 900 s: 0.68, the error's correlation time being tens of seconds); the bound 0.8
    leaves room for that scatter. The online pass must be bit-identical, and tau_mag_offline =
    tau_mag must reproduce the default offline output exactly.
    """
    fs = 50.0
    omega = wobble(fs, 900.0, amp=0.3)
    q_true = integrate(omega, fs)
    acc, gyr, mag0 = synth(q_true, omega)
    base = dataclasses.replace(  # a constant heading gain, no lag or bias learning
        AhrsParams(),
        tau_mag_offline=0.0,
        mag_head_th=0.0,
        mag_gyr_ref=0.0,
        mag_delay_auto=0.0,
        bias_mag=0.0,
        bias_tau_motion=0.0,
    )
    slow = dataclasses.replace(base, tau_mag_offline=4.0 * base.tau_mag)
    same = dataclasses.replace(base, tau_mag_offline=base.tau_mag)
    mse = np.zeros(2)
    for seed in (4, 5, 6):
        rng = np.random.default_rng(seed)
        noise = 0.02 * np.linalg.norm(mag0, axis=1).mean() * rng.standard_normal(mag0.shape)
        mag = mag0 + noise
        on = run_ahrs(acc, gyr, mag, fs, base)
        np.testing.assert_array_equal(on, run_ahrs(acc, gyr, mag, fs, slow))
        q_base = run_ahrs(acc, gyr, mag, fs, base, offline=True)
        np.testing.assert_array_equal(q_base, run_ahrs(acc, gyr, mag, fs, same, offline=True))
        for j, q in enumerate((q_base, run_ahrs(acc, gyr, mag, fs, slow, offline=True))):
            h, _ = errors_deg(q, q_true)
            mse[j] += float(np.mean(h[int(10 * fs) :] ** 2))
    assert np.sqrt(mse[1] / mse[0]) < 0.8, np.sqrt(mse)
