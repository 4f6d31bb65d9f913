"""Frames: NED references and PX4 (FRD body, NED world) logs converted to FLU / ENU."""

from __future__ import annotations

import io
import math
import zipfile

import numpy as np
from numpy.testing import assert_allclose

from imulab.core.frames import Q_FRD_TO_FLU, Q_NED_TO_ENU, ned_log_to_enu
from imulab.core.quaternion import from_axis_angle, qmul, qrotate
from imulab.io.loader import load

G0 = 9.80665


def _truth(n: int = 1500, rate: float = 250.0):
    """A board rocking about x at a 30 deg heading: t, acc (FLU, m/s^2), gyr (FLU), q (FLU->ENU)."""
    t = np.arange(n) / rate
    theta = 0.5 * np.sin(2 * math.pi * 0.4 * t)
    q = qmul(from_axis_angle([0, 0, 1], math.radians(30)), from_axis_angle([1, 0, 0], theta))
    acc = qrotate(np.column_stack([q[:, 0], -q[:, 1:]]), np.tile([0.0, 0.0, G0], (n, 1)))
    gyr = np.column_stack([0.5 * 2 * math.pi * 0.4 * np.cos(2 * math.pi * 0.4 * t), 0 * t, 0 * t])
    return t, acc, gyr, q


def _same_rotation(a: np.ndarray, b: np.ndarray) -> None:
    assert_allclose(np.abs(np.sum(a * b, axis=1)), 1.0, atol=1e-6)


def _rows(table: np.ndarray) -> list[str]:
    return [",".join(f"{v:.12g}" for v in row) for row in table]


def test_ned_to_enu_closed_form() -> None:
    _, acc, gyr, q = _truth(10)
    frd = acc * [1, -1, -1]
    q_ned = qmul(qmul(Q_NED_TO_ENU, q), Q_FRD_TO_FLU)  # the inverse conversion
    a2, g2, _, q2 = ned_log_to_enu(frd, gyr * [1, -1, -1], None, q_ned)
    assert_allclose(a2, acc, atol=1e-12)
    assert_allclose(g2, gyr, atol=1e-12)
    _same_rotation(q2, q)
    # at rest the specific force, rotated to the earth frame, points up in ENU
    assert_allclose(qrotate(q2, a2)[:, 2], G0, rtol=1e-9)


def test_a_reference_in_ned_is_converted_instead_of_scored_at_180_deg() -> None:
    t, acc, gyr, q = _truth()
    q_ned = qmul(Q_NED_TO_ENU, q)  # FLU body -> NED world
    header = "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,qw,qx,qy,qz"
    text = "\n".join([header, *_rows(np.column_stack([t, acc, gyr, q_ned]))]) + "\n"
    log = load(text.encode(), filename="ned.csv")
    _same_rotation(log.q_ref, q)
    assert log.meta["frame"] == "ned"
    assert any("only as body -> NED" in w and "--frame" in w for w in log.warnings)


def _px4_tables():
    t, acc, gyr, q = _truth()
    us = (1_000_000 + np.round(t * 1e6)).astype(np.int64)
    q_px4 = qmul(qmul(Q_NED_TO_ENU, q), Q_FRD_TO_FLU)
    return t, acc, gyr, q, us, acc * [1, -1, -1], gyr * [1, -1, -1], q_px4


def test_px4_sensor_combined_csv_is_converted_to_flu_enu() -> None:
    t, acc, gyr, q, us, acc_frd, gyr_frd, q_px4 = _px4_tables()
    header = (
        "timestamp,gyro_rad[0],gyro_rad[1],gyro_rad[2],gyro_integral_dt,"
        "accelerometer_timestamp_relative,accelerometer_m_s2[0],accelerometer_m_s2[1],"
        "accelerometer_m_s2[2],q[0],q[1],q[2],q[3]"
    )
    lines = [header]
    for i in range(t.size):
        cells = [str(us[i]), *(f"{v:.12g}" for v in gyr_frd[i]), "4000", "0"]
        cells += [f"{v:.12g}" for v in (*acc_frd[i], *q_px4[i])]
        lines.append(",".join(cells))
    log = load(("\n".join(lines) + "\n").encode(), filename="log_sensor_combined_0.csv")
    assert log.meta["format"] == "px4-csv" and log.meta["frame"] == "ned"
    assert log.units["t"] == "us"
    assert_allclose(log.rate, 250.0, rtol=1e-9)
    assert_allclose(log.acc, acc, atol=1e-9)
    assert_allclose(log.gyr, gyr, atol=1e-9)
    _same_rotation(log.q_ref, q)


def test_px4_csv_zip_merges_the_attitude_onto_the_sensor_timestamps() -> None:
    t, acc, gyr, q, us, acc_frd, gyr_frd, q_px4 = _px4_tables()
    sensors = [
        "timestamp,gyro_rad[0],gyro_rad[1],gyro_rad[2],accelerometer_m_s2[0],"
        "accelerometer_m_s2[1],accelerometer_m_s2[2]"
    ]
    sensors += [
        ",".join([str(u), *(f"{v:.12g}" for v in (*g, *a))])
        for u, g, a in zip(us, gyr_frd, acc_frd, strict=True)
    ]
    att = ["timestamp,q[0],q[1],q[2],q[3]"]
    att += [
        ",".join([str(u), *(f"{v:.12g}" for v in qq)])
        for u, qq in zip(us[::3], q_px4[::3], strict=True)
    ]
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        zf.writestr("flight_sensor_combined_0.csv", "\n".join(sensors) + "\n")
        zf.writestr("flight_vehicle_attitude_0.csv", "\n".join(att) + "\n")
    log = load(buf.getvalue(), filename="flight.zip")
    assert log.meta["format"] == "px4-csv"
    assert_allclose(log.acc, acc, atol=1e-9)
    inside = np.isfinite(log.q_ref[:, 0])
    assert inside.sum() >= t.size - 3
    assert_allclose(np.abs(np.sum(log.q_ref[inside] * q[inside], axis=1)), 1.0, atol=1e-4)


def test_frame_option_converts_a_csv_written_in_ned() -> None:
    t, acc, gyr, q, _, acc_frd, gyr_frd, q_px4 = _px4_tables()
    header = "t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,qw,qx,qy,qz"
    text = "\n".join([header, *_rows(np.column_stack([t, acc_frd, gyr_frd, q_px4]))]) + "\n"
    log = load(text.encode(), mapping={"frame": "ned"})
    assert_allclose(log.acc, acc, atol=1e-9)
    _same_rotation(log.q_ref, q)
    assert any("--frame ned" in w for w in log.warnings)


def test_a_text_formats_read_from_a_path_equals_load(tmp_path) -> None:
    from imulab.io import formats
    from imulab.io.formats import LoadOptions

    t, acc, gyr, q, us, acc_frd, gyr_frd, q_px4 = _px4_tables()
    header = "timestamp,gyro_rad[0],gyro_rad[1],gyro_rad[2],accelerometer_m_s2[0],"
    header += "accelerometer_m_s2[1],accelerometer_m_s2[2]"
    rows = [
        ",".join([str(u), *(f"{v:.12g}" for v in (*g, *a))])
        for u, g, a in zip(us, gyr_frd, acc_frd, strict=True)
    ]
    path = tmp_path / "sensor_combined.csv"
    path.write_text("\n".join([header, *rows]) + "\n")
    fmt = formats.detect(path.read_bytes()[:4096], path.name)
    assert fmt is not None and fmt.name == "px4-csv"
    direct = fmt.read(path, LoadOptions())  # what a registry dispatcher calls: no recursion
    assert_allclose(direct.acc, load(path).acc, rtol=0, atol=0)
    assert direct.warnings == load(path).warnings


def test_text_formats_do_not_claim_a_zip_or_gzip_head() -> None:
    import gzip

    from imulab.io import formats

    text = b"timestamp,gyro_rad[0],gyro_rad[1],gyro_rad[2]\n1,0,0,0\n"
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_STORED) as zf:
        zf.writestr("x_sensor_combined_0.csv", text)
    assert formats.detect(text, "a.csv").name == "px4-csv"
    assert formats.detect(buf.getvalue(), "a.zip") is None
    assert formats.detect(gzip.compress(text), "a.csv.gz") is None
