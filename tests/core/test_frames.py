"""PX4 NED/FRD -> ENU/FLU conversion: gravity at rest, a known heading, and the matrix identity."""

from __future__ import annotations

import numpy as np
from numpy.testing import assert_allclose

from imulab.core.frames import (
    FRD_TO_FLU,
    NED_TO_ENU,
    frd_ned_to_flu_enu,
    frd_to_flu,
    ned_to_enu,
)
from imulab.core.quaternion import from_axis_angle, qrotate, to_matrix


def test_rotations_are_proper_half_turns() -> None:
    for c in (FRD_TO_FLU, NED_TO_ENU):
        assert_allclose(c @ c.T, np.eye(3), atol=0)
        assert np.linalg.det(c) == 1.0
        assert_allclose(c @ c, np.eye(3), atol=0)


def test_gravity_at_rest_reads_up_in_flu_and_enu() -> None:
    # A level PX4 at rest: specific force -g on FRD z (up is -z_frd), attitude identity in NED.
    acc_frd = np.array([0.0, 0.0, -9.81])
    acc_flu = frd_to_flu(acc_frd)
    assert_allclose(acc_flu, [0.0, 0.0, 9.81])
    q = frd_ned_to_flu_enu(np.array([1.0, 0.0, 0.0, 0.0]))
    assert_allclose(qrotate(q, acc_flu), [0.0, 0.0, 9.81], atol=1e-12)
    # Level and heading north: FLU forward points north, left points west.
    assert_allclose(qrotate(q, [1.0, 0.0, 0.0]), [0.0, 1.0, 0.0], atol=1e-12)
    assert_allclose(qrotate(q, [0.0, 1.0, 0.0]), [-1.0, 0.0, 0.0], atol=1e-12)


def test_heading_east_and_a_roll() -> None:
    # Yaw +90 deg about NED down: forward points east. Then ENU forward must be +x (east).
    q_ned = from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)
    q = frd_ned_to_flu_enu(q_ned)
    assert_allclose(qrotate(q, [1.0, 0.0, 0.0]), [1.0, 0.0, 0.0], atol=1e-12)
    # Roll right wing down by 30 deg (about FRD x): the accelerometer sees gravity tilted; the
    # reference must rotate the measured specific force back to ENU up.
    roll = np.deg2rad(30.0)
    q_ned = from_axis_angle([1.0, 0.0, 0.0], roll)
    up_ned = np.array([0.0, 0.0, -9.81])  # specific force at rest, NED
    acc_frd = to_matrix(q_ned).T @ up_ned
    q = frd_ned_to_flu_enu(q_ned)
    assert_allclose(qrotate(q, frd_to_flu(acc_frd)), [0.0, 0.0, 9.81], atol=1e-12)
    # Right wing down = body y (right) has a down component: in FLU the left axis points up.
    assert qrotate(q, [0.0, 1.0, 0.0])[2] > 0.4


def test_matches_the_matrix_identity_on_random_attitudes() -> None:
    rng = np.random.default_rng(3)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    out = frd_ned_to_flu_enu(q)
    assert np.all(out[:, 0] >= 0.0)
    expected = NED_TO_ENU @ to_matrix(q) @ FRD_TO_FLU.T
    assert_allclose(to_matrix(out), expected, atol=1e-12)
    v = rng.normal(size=(50, 3))
    assert_allclose(ned_to_enu(v), v @ NED_TO_ENU.T, atol=0)
