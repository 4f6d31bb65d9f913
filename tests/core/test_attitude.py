"""estimate_attitude and the thesis-ekf core, on generated logs with a known orientation.

Oracles: closed-form orientations (static, known rotation, constant rate), an injected gyro bias,
and a slow numpy transcription of Watson's EKF (docs/algorithms.md) that the C core must
match to rounding.
"""

from __future__ import annotations

import numpy as np
import pytest

from imulab.core.attitude import ESTIMATORS, estimate_attitude
from imulab.core.log import ImuLog
from imulab.core.quaternion import from_axis_angle, from_rotvec, qconj, qmul, qrotate_inv
from imulab.errors import InputError
from imulab.eval.metrics import attitude_errors

G_UP = np.array([0.0, 0.0, 9.81])
B_ENU = np.array([0.0, 20.0, -40.0])  # north and down, uT


def angle_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Rotation angle between unit quaternions, degrees (rows)."""
    d = np.abs(np.sum(np.atleast_2d(a) * np.atleast_2d(b), axis=-1))
    return np.degrees(2 * np.arccos(np.clip(d, 0, 1)))


def make_log(
    q: np.ndarray,
    gyr: np.ndarray,
    fs: float,
    rng: np.random.Generator | None = None,
    mag: bool = True,
    noise: tuple[float, float, float] = (0.0, 0.0, 0.0),
) -> ImuLog:
    """Sensor signals of the orientation series q (n, 4) and rates gyr (n, 3)."""
    n = q.shape[0]
    rng = rng or np.random.default_rng(0)
    acc = qrotate_inv(q, G_UP) + rng.normal(0, noise[0], (n, 3))
    m = qrotate_inv(q, B_ENU) + rng.normal(0, noise[2], (n, 3))
    g = gyr + rng.normal(0, noise[1], (n, 3))
    return ImuLog(
        t=np.arange(n) / fs,
        acc=acc,
        gyr=g,
        mag=m if mag else None,
        q_ref=q.copy(),
        rate=fs,
    )


def static_log(q0: np.ndarray, n: int, fs: float = 100.0, bias=(0.0, 0.0, 0.0), **kw) -> ImuLog:
    q = np.tile(q0, (n, 1))
    return make_log(q, np.tile(np.asarray(bias, float), (n, 1)), fs, **kw)


def rotating_log(n: int, fs: float, seed: int = 1) -> ImuLog:
    """Smooth random rotation: q[k] = q[k-1] * exp(gyr[k] dt / 2) exactly."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    freqs = rng.uniform(0.1, 0.6, 3)
    phases = rng.uniform(0, 2 * np.pi, 3)
    gyr = 0.8 * np.sin(2 * np.pi * freqs * t[:, None] + phases)
    steps = from_rotvec(gyr / fs)
    q = np.empty((n, 4))
    q[0] = from_rotvec(np.array([0.2, -0.1, 0.5]))
    for k in range(1, n):
        q[k] = qmul(q[k - 1], steps[k])
    return make_log(q, gyr, fs, rng)


# --- a slow numpy transcription of Watson's EKF (docs/algorithms.md) ---------------------


def _rt(q: np.ndarray) -> np.ndarray:
    """R(q)^T in the homogeneous quadratic form of Watson's code."""
    w, x, y, z = q
    r = np.array(
        [
            [w * w + x * x - y * y - z * z, 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), w * w - x * x + y * y - z * z, 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), w * w - x * x - y * y + z * z],
        ]
    )
    return r.T


def _jac(q: np.ndarray, ref: np.ndarray, eps: float = 1e-7) -> np.ndarray:
    """d(R(q)^T ref)/dq by central differences of the quadratic form (exact for a quadratic)."""
    out = np.empty((3, 4))
    for j in range(4):
        d = np.zeros(4)
        d[j] = eps
        out[:, j] = (_rt(q + d) @ ref - _rt(q - d) @ ref) / (2 * eps)
    return out


def watson_twin(acc, gyr, mag, dt, qb=0.2, ra=5e5, rm=1e7, p0=1e8):
    n = acc.shape[0]
    x = np.array([1.0, 0, 0, 0, 0, 0, 0])
    p = np.eye(7) * p0
    qq = np.diag([0, 0, 0, 0, qb, qb, qb])
    out = np.empty((n, 4))
    for k in range(n):
        q = x[:4]
        wx, wy, wz = gyr[k] - x[4:]
        om = np.array([[0, -wx, -wy, -wz], [wx, 0, wz, -wy], [wy, -wz, 0, wx], [wz, wy, -wx, 0]])
        q0, q1, q2, q3 = q
        f = np.eye(7)
        f[:4, :4] += dt / 2 * om
        f[:4, 4:] = (
            dt / 2 * np.array([[q1, q2, q3], [-q0, q3, -q2], [-q3, -q0, q1], [q2, -q1, -q0]])
        )
        qn = f[:4, :4] @ q
        x = np.concatenate([qn / np.linalg.norm(qn), x[4:]])
        p = f @ p @ f.T + qq
        q = x[:4]
        za = -acc[k] / np.linalg.norm(acc[k])
        mu = mag[k] / np.linalg.norm(mag[k])
        me = _rt(q).T @ mu
        bref = np.array([0.0, np.hypot(me[0], me[1]), me[2]])
        z = np.concatenate([za, mu])
        h = np.concatenate([_rt(q) @ np.array([0, 0, -1.0]), _rt(q) @ bref])
        hm = np.zeros((6, 7))
        hm[:3, :4] = _jac(q, np.array([0, 0, -1.0]))
        hm[3:, :4] = _jac(q, bref)
        s = hm @ p @ hm.T + np.diag([ra] * 3 + [rm] * 3)
        kk = p @ hm.T @ np.linalg.inv(s)
        x = x + kk @ (z - h)
        p = (np.eye(7) - kk @ hm) @ p
        x[:4] /= np.linalg.norm(x[:4])
        out[k] = x[:4]
    return out


def test_c_core_matches_numpy_transcription():
    log = rotating_log(300, 100.0, seed=3)
    ours = estimate_attitude(log, "thesis-ekf").q
    twin = watson_twin(log.acc, log.gyr, log.mag, 1.0 / log.rate)
    twin = np.where(twin[:, :1] < 0, -twin, twin)
    np.testing.assert_allclose(ours, twin, rtol=0, atol=1e-7)


# --- closed-form orientations ---------------------------------------------------------------


def test_static_level_is_gravity_aligned():
    log = static_log(np.array([1.0, 0, 0, 0]), 1000, noise=(0.02, 0.001, 0.2))
    res = estimate_attitude(log, "thesis-ekf", init="sample")
    up = qrotate_inv(res.q[-200:], np.array([0.0, 0.0, 1.0]))
    tilt = np.degrees(np.arccos(np.clip(up[:, 2], -1, 1)))
    assert tilt.max() < 0.1
    assert res.q.shape == (1000, 4) and res.euler_deg.shape == (1000, 3)


@pytest.mark.parametrize("mag", [True, False])
def test_known_rotation_converges(mag):
    q0 = from_rotvec(np.array([0.35, -0.2, 0.9]))
    log = static_log(q0, 6000, fs=100.0)
    res = estimate_attitude(log, "thesis-ekf", mag=mag)  # Watson's start: identity
    if mag:
        assert angle_deg(res.q[-1], q0)[0] < 0.1
    else:  # 6-axis: only the inclination is observable
        up_est = qrotate_inv(res.q[-1], np.array([0.0, 0, 1]))
        up_true = qrotate_inv(q0, np.array([0.0, 0, 1]))
        assert np.degrees(np.arccos(np.clip(up_est @ up_true, -1, 1))) < 0.1
    assert res.params["mag"] is mag


def test_constant_rate_about_z_integrates_exactly():
    fs, rate, n = 100.0, 0.5, 1000
    ang = rate * np.arange(n) / fs
    q = from_axis_angle([0, 0, 1], ang)
    gyr = np.tile([0.0, 0.0, rate], (n, 1))
    res = estimate_attitude(make_log(q, gyr, fs), "thesis-ekf", init="sample")
    assert angle_deg(res.q, q).max() < 0.05
    expect = (np.degrees(ang) + 180) % 360 - 180
    np.testing.assert_allclose(res.euler_deg[:, 2], expect, atol=0.05)


def test_bias_estimate_converges_to_injected_bias():
    bias = np.array([0.01, -0.02, 0.015])
    q0 = from_rotvec(np.array([0.3, 0.2, -0.5]))
    res = estimate_attitude(static_log(q0, 6000, fs=100.0, bias=bias), "thesis-ekf")
    np.testing.assert_allclose(res.bias[-1], bias, rtol=0.1)
    assert angle_deg(res.q[-1], q0)[0] < 0.2


def _optional(est: str) -> None:
    mod = {"vqf": "vqf", "vqf-offline": "vqf", "madgwick": "ahrs"}.get(est)
    if mod:
        pytest.importorskip(mod)


@pytest.mark.parametrize("estimator", ESTIMATORS)
def test_output_convention_yaw_plus_90(estimator):
    """Sensor rotated +90 deg about up (its x axis points north): yaw +90, ENU convention."""
    _optional(estimator)
    q0 = from_axis_angle([0, 0, 1], np.pi / 2)
    log = static_log(q0, 6000, fs=100.0)
    res = estimate_attitude(log, estimator)
    assert abs(res.euler_deg[-1, 2] - 90.0) < 0.5
    assert abs(res.euler_deg[-1, 0]) < 0.5 and abs(res.euler_deg[-1, 1]) < 0.5


@pytest.mark.parametrize("estimator", ["vqf", "vqf-offline", "madgwick"])
def test_bench_estimators_follow_our_convention(estimator):
    """VQF (ENU already) and Madgwick (ahrs: NWU, converted) recover a known tilted orientation."""
    _optional(estimator)
    q0 = from_rotvec(np.array([0.3, -0.2, 0.8]))
    res = estimate_attitude(static_log(q0, 4000, fs=100.0), estimator)
    assert angle_deg(res.q[-1], q0)[0] < 0.5


def test_moving_log_tracks_truth():
    log = rotating_log(3000, 100.0)
    res = estimate_attitude(log, "thesis-ekf", init="sample")
    err = angle_deg(res.q, log.q_ref)
    assert err[500:].max() < 0.5  # noise-free signals: only the Euler step's error


def test_filtered_input_runs_the_kalman_preset():
    log = rotating_log(2000, 100.0)
    res = estimate_attitude(log, "thesis-ekf", input="filtered", filter_preset="thesis")
    assert res.input == "filtered"
    assert res.params["filter"]["preset"] == "thesis"
    raw = estimate_attitude(log, "thesis-ekf")
    assert not np.allclose(res.q, raw.q)


# --- bad input --------------------------------------------------------------------------------


def test_no_gyroscope_refused():
    log = static_log(np.array([1.0, 0, 0, 0]), 100)
    log = ImuLog(t=log.t, acc=log.acc, gyr=None, mag=log.mag, q_ref=None, rate=log.rate)
    with pytest.raises(InputError, match="no gyroscope"):
        estimate_attitude(log)


def test_nan_sample_named():
    log = static_log(np.array([1.0, 0, 0, 0]), 100)
    acc = log.acc.copy()
    acc[17, 1] = np.nan
    bad = ImuLog(t=log.t, acc=acc, gyr=log.gyr, mag=log.mag, q_ref=None, rate=log.rate)
    with pytest.raises(InputError, match=r"acc_y: non-finite value at row 17"):
        estimate_attitude(bad)


def test_unknown_names_refused():
    log = static_log(np.array([1.0, 0, 0, 0]), 100)
    with pytest.raises(InputError, match="unknown estimator"):
        estimate_attitude(log, "kalman9000")
    with pytest.raises(InputError, match="unknown input"):
        estimate_attitude(log, input="cooked")
    with pytest.raises(InputError, match="unknown option"):
        estimate_attitude(log, "thesis-ekf", beta=0.1)
    with pytest.raises(InputError, match="init must be"):
        estimate_attitude(log, "thesis-ekf", init="random")
    with pytest.raises(InputError, match="thesis-ekf"):
        estimate_attitude(log, "thesis-ekf", r_acc=-1.0)


def test_binding_is_strict():
    from imulab import _core

    n = 10
    acc = np.tile([0.0, 0, 9.81], (n, 1))
    gyr = np.zeros((n, 3))
    q = np.empty((n, 4))
    with pytest.raises(TypeError, match="acc"):
        _core.ekf_thesis(acc.astype(np.float32), gyr, None, 0.01, None, q)
    with pytest.raises(ValueError, match="q_out"):
        _core.ekf_thesis(acc, gyr, None, 0.01, None, np.empty((n, 3)))
    with pytest.raises(ValueError, match="gyr"):
        _core.ekf_thesis(acc, np.zeros((n - 1, 3)), None, 0.01, None, q)
    with pytest.raises(TypeError, match="acc"):
        _core.ekf_thesis(np.asfortranarray(acc), gyr, None, 0.01, None, q)
    gyr[4, 2] = np.inf
    with pytest.raises(ValueError, match="row 4"):
        _core.ekf_thesis(acc, gyr, None, 0.01, None, q)


def test_uneven_timestamps_use_each_step():
    """With t given, each step integrates over its own dt: a constant rate still integrates."""
    rng = np.random.default_rng(5)
    dts = rng.uniform(0.005, 0.015, 999)
    t = np.concatenate([[0.0], np.cumsum(dts)])
    rate = 0.4
    q = from_axis_angle([0, 0, 1], rate * t)
    log = make_log(q, np.tile([0.0, 0, rate], (1000, 1)), 100.0)
    log = ImuLog(t=t, acc=log.acc, gyr=log.gyr, mag=log.mag, q_ref=q, rate=100.0)
    res = estimate_attitude(log, "thesis-ekf", init="sample")
    assert angle_deg(res.q, q).max() < 0.05
    # the result is an earth-frame rotation: q_est * conj(q_true) is near identity
    assert np.allclose(np.abs(qmul(res.q, qconj(q))[:, 0]), 1.0, atol=1e-6)


def test_imulab_rest_thresholds_follow_the_logs_own_noise():
    # A tactical-grade simulated sensor (ADIS16405 class: gyro white noise 2 deg/sqrt(h), turn-on
    # bias 3 deg/s 1-sigma) on the AUV profile: with the default thresholds (set for a quieter
    # sensor) rest is never detected and the uncorrected bias drags heading far off (measured
    # 57 deg); with thresholds from the log's own second-difference noise floor the estimator
    # finds its rests, estimates the bias and stays within a few degrees (measured 1.2 deg).
    from imulab.sim import simulate

    log = simulate(duration=180.0, rate=100.0, profile="auv", sensor="adis16405", seed=3).log
    own = estimate_attitude(log, estimator="imulab")
    fixed = estimate_attitude(log, estimator="imulab", noise_thresholds=False)
    e_own = attitude_errors(own.q, log.q_ref, log.movement)
    e_fixed = attitude_errors(fixed.q, log.q_ref, log.movement)
    assert e_own.total_rmse_deg < 3.0
    assert e_fixed.total_rmse_deg > 10.0
