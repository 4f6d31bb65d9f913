"""Motion profiles: the truth is exactly self-consistent (invariants, independent oracles)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from imulab.core import quaternion as quat
from imulab.sim import GRAVITY, PROFILES, make_trajectory


def _rotation(q_wxyz: np.ndarray) -> Rotation:
    """scipy Rotation (scalar-last) of wxyz quaternions: an independent implementation."""
    return Rotation.from_quat(np.roll(q_wxyz, -1, axis=-1))


@pytest.mark.parametrize("profile", list(PROFILES))
def test_integrating_true_rate_reproduces_true_orientation(profile: str) -> None:
    # Oracle: a sequential loop of rotation matrices, R_k = R_{k-1} Exp(omega_k dt) (gyro sample
    # k covers the step ending at t_k) with the exponential from scipy (Rodrigues), against the
    # simulator's vectorized quaternion scan.
    rate = 200.0
    traj = make_trajectory(profile, 60.0, rate)
    steps = Rotation.from_rotvec(traj.gyr[1:] / rate).as_matrix()
    r = _rotation(traj.q[0]).as_matrix()
    worst = 0.0
    truth = _rotation(traj.q).as_matrix()
    for k in range(steps.shape[0]):
        r = r @ steps[k]
        if k % 50 == 49 or k == steps.shape[0] - 1:
            err = Rotation.from_matrix(truth[k + 1].T @ r).magnitude()
            worst = max(worst, float(err))
    assert worst < 1e-9, f"{profile}: integrated rate is {worst:.3g} rad off the truth"


@pytest.mark.parametrize("profile", list(PROFILES))
def test_shapes_units_and_rest_periods(profile: str) -> None:
    traj = make_trajectory(profile, 30.0, 100.0)
    n = 3000
    assert traj.t.shape == (n,) and traj.q.shape == (n, 4) and traj.gyr.shape == (n, 3)
    assert traj.acc.shape == (n, 3) and traj.vel.shape == (n, 3) and traj.movement.dtype == bool
    np.testing.assert_allclose(np.diff(traj.t), 0.01, rtol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(traj.q, axis=1), 1.0, rtol=0, atol=1e-14)
    # the first and last 3 s (10 % of the log) are at rest: specific force is gravity exactly
    rest = traj.t < 3.0
    assert not traj.movement[rest].any()
    np.testing.assert_allclose(np.linalg.norm(traj.acc[rest], axis=1), GRAVITY, rtol=1e-12)
    if profile == "static":
        assert not traj.movement.any()
    elif profile == "fast-rotation-breaks":  # rests from 7 s to 10 s, 17 s to 20 s, ...
        assert traj.movement[(traj.t > 5.0) & (traj.t < 6.5)].all()
        assert not traj.movement[(traj.t > 7.5) & (traj.t < 9.5)].any()
    else:
        assert traj.movement[(traj.t > 5.0) & (traj.t < 25.0)].all()


def test_vehicle_specific_force_matches_velocity_derivative() -> None:
    # Oracle: central differences of the ENU velocity against R(q) (f - R^T g), O(dt^2).
    rate = 400.0
    traj = make_trajectory("vehicle", 60.0, rate)
    up = np.array([0.0, 0.0, GRAVITY])
    a_earth = _rotation(traj.q).apply(traj.acc) - up
    dv = (traj.vel[2:] - traj.vel[:-2]) * (rate / 2.0)
    # the rate is piecewise constant over a step: compare at the step midpoints' average
    mid = 0.5 * (a_earth[1:-1] + 0.5 * (a_earth[:-2] + a_earth[2:]))
    err = np.abs(dv - mid).max()
    assert err < 2e-3, err
    assert np.abs(a_earth).max() > 2.0  # it does accelerate and turn
    # position is the trapezoidal integral of velocity
    np.testing.assert_allclose(
        traj.pos[-1], np.trapezoid(traj.vel, dx=1.0 / rate, axis=0), rtol=1e-12
    )


def test_vehicle_turns_are_ninety_degrees() -> None:
    # The second turn (30 s to 38 s, after the ramp-up) is -90 deg of heading by design; the
    # midpoint-sampled rate integrates the parabolic yaw-rate bump with the midpoint rule, whose
    # error is known in closed form: (pi / 2) h^2 / (2 T^2) for step h and turn length T.
    h, length = 1.0 / 200.0, 8.0
    traj = make_trajectory("vehicle", 120.0, 200.0)
    i0, i1 = int(30.0 * 200), int(38.0 * 200)
    turn = _rotation(traj.q[i1]) * _rotation(traj.q[i0]).inv()
    expected = -(np.pi / 2) * (1.0 + h**2 / (2 * length**2))
    np.testing.assert_allclose(turn.as_rotvec(), [0.0, 0.0, expected], rtol=0, atol=1e-12)
    # level road: the body z axis stays vertical
    np.testing.assert_allclose(_rotation(traj.q).apply([0.0, 0.0, 1.0])[:, 2], 1.0, atol=1e-12)


def test_auv_follows_its_designed_roll_and_pitch() -> None:
    # The rate is the Euler kinematics of roll 10 deg sin(2 pi t / 9), pitch 5 deg
    # sin(2 pi t / 13 + 0.6) inside the envelope; the integrated orientation follows them to
    # second order in dt (rates sampled at the step midpoints).
    traj = make_trajectory("auv", 120.0, 200.0)
    t = traj.t
    inside = (t > 9.0) & (t < 111.0)  # envelope W = 1 (5 s rest + 4 s ramp)
    euler = _rotation(traj.q).as_euler("ZYX")  # yaw, pitch, roll (intrinsic)
    roll = np.radians(10.0) * np.sin(2 * np.pi * t / 9.0)
    pitch = np.radians(5.0) * np.sin(2 * np.pi * t / 13.0 + 0.6)
    assert np.abs(euler[inside, 2] - roll[inside]).max() < 1e-5
    assert np.abs(euler[inside, 1] - pitch[inside]).max() < 1e-5


def test_quaternion_scan_matches_sequential_products() -> None:
    # Invariant of the two-level scan for lengths that are not perfect squares.
    rng = np.random.default_rng(3)
    for m in (1, 2, 7, 50, 101):
        steps = quat.exp_half(rng.normal(size=(m, 3)), 0.1)
        q0 = quat.from_euler(0.3, -0.2, 1.0)
        track = quat.cumulative_product(q0, steps)
        q = q0.copy()
        for k in range(m):
            q = quat.qmul(q, steps[k])
            assert quat.angle(q, track[k + 1]) < 1e-13
