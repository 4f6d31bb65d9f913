"""BROAD's attitude error metric and the Euler-angle errors, against hand-computed cases."""

from __future__ import annotations

import numpy as np
import pytest

from imulab.core.quaternion import from_axis_angle, from_rotvec, qmul
from imulab.errors import InputError
from imulab.eval.metrics import attitude_errors, clean_quaternions, euler_deg


def random_q(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_identical_is_zero():
    q = random_q(50)
    e = attitude_errors(q, q)
    for f in ("total", "heading", "inclination", "roll", "pitch", "yaw"):
        assert getattr(e, f"{f}_rmse_deg") == pytest.approx(0.0, abs=1e-5)
    assert e.n_used == 50
    # the sign of a quaternion does not matter
    assert attitude_errors(-q, q).total_rmse_deg == pytest.approx(0.0, abs=1e-5)


@pytest.mark.parametrize(
    ("axis", "total", "heading", "inclination"),
    [((1, 0, 0), 10, 0, 10), ((0, 1, 0), 10, 0, 10), ((0, 0, 1), 10, 10, 0)],
)
def test_known_earth_frame_rotation(axis, total, heading, inclination):
    q_ref = random_q(20, seed=1)
    q_est = qmul(from_axis_angle(axis, np.radians(10.0)), q_ref)  # q_err = rot(axis, 10 deg)
    e = attitude_errors(q_est, q_ref)
    assert e.total_rmse_deg == pytest.approx(total, abs=1e-9)
    assert e.heading_rmse_deg == pytest.approx(heading, abs=1e-9)
    assert e.inclination_rmse_deg == pytest.approx(inclination, abs=1e-9)
    np.testing.assert_allclose(e.total_deg, total, atol=1e-9)


def test_roll_pitch_yaw_errors_from_level_reference():
    q_ref = np.tile([1.0, 0, 0, 0], (5, 1))
    e = attitude_errors(from_axis_angle([1, 0, 0], np.radians(7.0)) * np.ones((5, 1)), q_ref)
    assert e.roll_rmse_deg == pytest.approx(7.0, abs=1e-9)
    assert e.pitch_rmse_deg == pytest.approx(0.0, abs=1e-9)
    e = attitude_errors(np.tile(from_axis_angle([0, 0, 1], np.radians(-12.0)), (5, 1)), q_ref)
    assert e.yaw_rmse_deg == pytest.approx(12.0, abs=1e-9)
    np.testing.assert_allclose(e.yaw_err_deg, -12.0, atol=1e-9)


def test_yaw_error_wraps():
    q_ref = np.tile(from_axis_angle([0, 0, 1], np.radians(179.0)), (3, 1))
    q_est = np.tile(from_axis_angle([0, 0, 1], np.radians(-179.0)), (3, 1))
    e = attitude_errors(q_est, q_ref)
    assert e.yaw_rmse_deg == pytest.approx(2.0, abs=1e-9)
    assert e.heading_rmse_deg == pytest.approx(2.0, abs=1e-9)


def test_rmse_is_root_mean_square_of_sample_errors():
    q_ref = np.tile([1.0, 0, 0, 0], (2, 1))
    q_est = np.stack(
        [from_axis_angle([1, 0, 0], np.radians(3.0)), from_axis_angle([0, 1, 0], np.radians(4.0))]
    )
    e = attitude_errors(q_est, q_ref)
    assert e.total_rmse_deg == pytest.approx(np.sqrt((9 + 16) / 2), abs=1e-9)
    assert e.inclination_rmse_deg == pytest.approx(np.sqrt((9 + 16) / 2), abs=1e-9)


def test_nan_and_zero_reference_rows_are_ignored():
    q_ref = random_q(10, seed=2)
    q_est = q_ref.copy()
    q_est[:5] = qmul(from_axis_angle([0, 0, 1], np.radians(5.0)), q_ref[:5])
    q_ref_bad = q_ref.copy()
    q_ref_bad[5:8] = np.nan
    q_ref_bad[8] = 0.0  # an optical tracker's "lost" marker
    e = attitude_errors(q_est, q_ref_bad)
    assert e.n_used == 6  # 5 rotated + row 9
    assert e.total_rmse_deg == pytest.approx(np.sqrt(5 * 25 / 6), abs=1e-9)
    assert np.isnan(e.total_deg[5:9]).all() and np.isfinite(e.total_deg[:5]).all()


def test_movement_mask_restricts_the_average():
    q_ref = random_q(10, seed=3)
    q_est = q_ref.copy()
    q_est[:4] = qmul(from_axis_angle([1, 0, 0], np.radians(6.0)), q_ref[:4])
    moving = np.zeros(10, bool)
    moving[:4] = True
    assert attitude_errors(q_est, q_ref, movement=moving).total_rmse_deg == pytest.approx(6.0)
    assert attitude_errors(q_est, q_ref).total_rmse_deg == pytest.approx(np.sqrt(0.4 * 36))
    with pytest.raises(InputError, match="movement"):
        attitude_errors(q_est, q_ref, movement=np.ones(9, bool))
    # a log that never moves (a static recording) is scored over all its valid samples
    still = attitude_errors(q_est, q_ref, movement=np.zeros(10, bool))
    assert still.total_rmse_deg == pytest.approx(np.sqrt(0.4 * 36))


def test_heading_alignment_removes_a_constant_offset():
    rng = np.random.default_rng(4)
    q_ref = random_q(200, seed=5)
    small = from_rotvec(rng.normal(0, np.radians(0.5), (200, 3)))
    q_est = qmul(from_axis_angle([0, 0, 1], np.radians(25.0)), qmul(small, q_ref))
    plain = attitude_errors(q_est, q_ref)
    aligned = attitude_errors(q_est, q_ref, align_heading=True)
    assert plain.heading_aligned is False and aligned.heading_aligned is True
    assert aligned.heading_offset_deg == pytest.approx(25.0, abs=0.2)
    assert plain.heading_offset_deg == pytest.approx(25.0, abs=0.2)  # measured either way
    assert plain.total_rmse_deg > 24.0
    assert aligned.total_rmse_deg < 2.0
    # the offset does not touch the inclination
    assert aligned.inclination_rmse_deg == pytest.approx(plain.inclination_rmse_deg, rel=1e-6)


def test_euler_closed_forms():
    np.testing.assert_allclose(euler_deg(from_axis_angle([0, 0, 1], np.radians(30.0))), [0, 0, 30])
    np.testing.assert_allclose(
        euler_deg(from_axis_angle([1, 0, 0], np.radians(20.0))), [20, 0, 0], atol=1e-12
    )
    np.testing.assert_allclose(
        euler_deg(from_axis_angle([0, 1, 0], np.radians(-15.0))), [0, -15, 0], atol=1e-12
    )
    # ZYX intrinsic: q = qz(yaw) qy(pitch) qx(roll)
    q = qmul(
        from_axis_angle([0, 0, 1], np.radians(40.0)),
        qmul(from_axis_angle([0, 1, 0], np.radians(-25.0)), from_axis_angle([1, 0, 0], 0.3)),
    )
    np.testing.assert_allclose(euler_deg(q), [np.degrees(0.3), -25.0, 40.0], atol=1e-10)


def test_bad_references_refused():
    q = random_q(5)
    with pytest.raises(InputError, match="rows"):
        attitude_errors(q, q[:4])
    with pytest.raises(InputError, match=r"\(n, 4\)"):
        attitude_errors(q, q[:, :3])
    bad = q.copy()
    bad[3] *= 57.3  # e.g. degrees in a quaternion column
    with pytest.raises(InputError, match="row 3 has norm"):
        attitude_errors(q, bad)
    with pytest.raises(InputError, match="no sample with a valid reference"):
        attitude_errors(q, np.full((5, 4), np.nan))
    inf = q.copy()
    inf[2, 0] = np.inf
    with pytest.raises(InputError, match="infinite value at row 2"):
        clean_quaternions(inf)


def test_clean_quaternions_normalizes():
    q = random_q(4) * 1.05
    out = clean_quaternions(q)
    np.testing.assert_allclose(np.linalg.norm(out, axis=1), 1.0, rtol=1e-15)


def test_3d_readout_uses_the_rmse_tables_error_formula() -> None:
    """The 3D view's per-sample readout and attitude_errors agree to 1e-9 deg, sample by sample."""
    from imulab.core.quaternion import from_rotvec, qmul
    from imulab.eval.metrics import attitude_errors
    from imulab.viz.scene import attitude_error_deg

    rng = np.random.default_rng(8)
    q_ref = from_rotvec(rng.normal(size=(200, 3)))
    q_est = qmul(q_ref, from_rotvec(0.3 * rng.normal(size=(200, 3))))
    table = attitude_errors(q_est, q_ref)
    for i in range(200):
        total, incl, head = attitude_error_deg(q_est[i], q_ref[i])
        assert abs(total - table.total_deg[i]) < 1e-9
        assert abs(incl - table.inclination_deg[i]) < 1e-9
        assert abs(head - table.heading_deg[i]) < 1e-9
    # and the closed forms: an earth-frame tilt of 5 deg, an earth-frame yaw of 3 deg (BROAD's
    # acos loses precision near 0: sqrt(eps) rad, about 1e-6 deg, on a zero component)
    roll = qmul(from_rotvec([np.radians(5.0), 0.0, 0.0]), q_ref[0])  # about earth x
    np.testing.assert_allclose(attitude_error_deg(roll, q_ref[0]), (5.0, 5.0, 0.0), atol=1e-5)
    yaw = qmul(from_rotvec([0.0, 0.0, np.radians(3.0)]), q_ref[0])
    np.testing.assert_allclose(attitude_error_deg(yaw, q_ref[0]), (3.0, 0.0, 3.0), atol=1e-5)
