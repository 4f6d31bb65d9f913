"""Phone exports, written here in the layouts their apps document: Sensor Logger (iOS, Android;
awesome-sensor-logger UNITS.md and COORDINATES.md) and phyphox (CSV and zip)."""

from __future__ import annotations

import math

import numpy as np
from numpy.testing import assert_allclose
from zipfiles import zip_bytes

from imulab.core.frames import Q_ENU_FROM_NWU
from imulab.core.quaternion import from_axis_angle, qmul, qrotate
from imulab.io.loader import load

G0 = 9.80665
EPOCH_NS = 1_700_000_000_000_000_000


def _motion(n: int = 600, rate: float = 100.0):
    """Phone tilting about x: t (s), specific force f (m/s^2, +g up at rest, device axes),
    gravity part g_dev, user part u_dev, gyro (rad/s), q (device -> ENU)."""
    t = np.arange(n) / rate
    theta = 0.4 * np.sin(2 * math.pi * 0.5 * t)
    q = from_axis_angle([1, 0, 0], theta)
    up = qrotate(np.column_stack([q[:, 0], -q[:, 1:]]), np.tile([0.0, 0.0, G0], (n, 1)))
    user = np.column_stack([0.3 * np.sin(t), 0.1 * np.cos(3 * t), 0.05 * t / t[-1]])
    gyr = np.column_stack([0.4 * math.pi * np.cos(2 * math.pi * 0.5 * t), 0 * t, 0 * t])
    return t, up + user, up, user, gyr, q


def _sl(t: np.ndarray, xyz: np.ndarray) -> str:
    lines = ["time,seconds_elapsed,z,y,x"]
    for ts, (x, y, z) in zip(t, xyz, strict=True):
        lines.append(f"{EPOCH_NS + round(ts * 1e9)},{ts:.9f},{z:.12g},{y:.12g},{x:.12g}")
    return "\n".join(lines) + "\n"


def _orientation(t: np.ndarray, q: np.ndarray) -> str:
    lines = ["time,seconds_elapsed,qz,qy,qx,qw,roll,pitch,yaw"]
    for ts, (w, x, y, z) in zip(t, q, strict=True):
        lines.append(
            f"{EPOCH_NS + round(ts * 1e9)},{ts:.9f},{z:.12g},{y:.12g},{x:.12g},{w:.12g},0,0,0"
        )
    return "\n".join(lines) + "\n"


def _meta(platform: str) -> str:
    return (
        "version,device name,recording epoch time,recording time,recording timezone,platform,"
        "appVersion,device id,sensors,sampleRateMs,standardisation,platform version\n"
        f"3,Pixel 7,1700000000000,2023-11-14_22-13-20,UTC,{platform},1.40,abc,x,10,false,14\n"
    )


def test_android_specific_force_is_user_acceleration_plus_gravity() -> None:
    t, f, g, u, gyr, _ = _motion()
    data = zip_bytes(
        {
            "rec/Accelerometer.csv": _sl(t, u),
            "rec/Gravity.csv": _sl(t, g),
            "rec/Gyroscope.csv": _sl(t, gyr),
            "rec/Metadata.csv": _meta("android"),
        }
    )
    log = load(data, filename="rec.zip")
    assert log.meta["format"] == "sensor-logger" and log.meta["device"] == "Pixel 7"
    assert_allclose(log.acc, f, atol=1e-9)
    assert_allclose(log.gyr, gyr, atol=1e-12)
    assert any("Accelerometer.csv (user acceleration) + Gravity.csv" in w for w in log.warnings)


def test_ios_prefers_the_uncalibrated_streams_in_g_with_the_opposite_sign() -> None:
    t, f, g, u, gyr, q = _motion()
    bias = np.array([0.01, -0.02, 0.005])
    data = zip_bytes(
        {
            "Accelerometer.csv": _sl(t, -u),  # iOS: inertial-force sign
            "Gravity.csv": _sl(t, -g),
            "AccelerometerUncalibrated.csv": _sl(t, -f / G0),  # iOS: in g
            "Gyroscope.csv": _sl(t, gyr),
            "GyroscopeUncalibrated.csv": _sl(t, gyr + bias),
            "Orientation.csv": _orientation(t, qmul(Q_ENU_FROM_NWU * [1, -1, -1, -1], q)),
            "Metadata.csv": _meta("ios"),
        }
    )
    log = load(data, filename="ios.zip")
    assert_allclose(log.acc, f, atol=1e-9)
    assert_allclose(log.gyr, gyr + bias, atol=1e-12)  # the uncalibrated gyro: raw, with bias
    assert log.mapping["acc_x"] == "AccelerometerUncalibrated.csv:x"
    assert log.meta["platform"] == "ios"
    assert "phone's own" in log.meta["reference"]
    assert_allclose(np.abs(np.sum(log.q_ref * q, axis=1)), 1.0, atol=1e-6)  # NWU -> ENU
    assert any("not a ground truth" in w for w in log.warnings)


def _phyphox(t: np.ndarray, quantity: str, unit: str, xyz: np.ndarray) -> str:
    head = ",".join(
        f'"{c}"'
        for c in ["Time (s)", *(f"{quantity} {a} ({unit})" for a in "xyz"), f"Absolute ({unit})"]
    )
    rows = [
        ",".join(f"{v:.12g}" for v in (ts, *v3, float(np.linalg.norm(v3))))
        for ts, v3 in zip(t, xyz, strict=True)
    ]
    return "\n".join([head, *rows]) + "\n"


def test_phyphox_zip_uses_acceleration_with_g_and_skips_linear_acceleration() -> None:
    t, f, g, u, gyr, _ = _motion()
    data = zip_bytes(
        {
            "Accelerometer.csv": _phyphox(t, "Acceleration", "m/s^2", f),
            "Linear Accelerometer.csv": _phyphox(t + 0.002, "Linear Acceleration", "m/s^2", u),
            "Gyroscope.csv": _phyphox(t + 0.001, "Gyroscope", "rad/s", gyr),
            "meta/device.csv": (
                '"property","value"\n"deviceModel","SM-G991B"\n"deviceBrand","samsung"\n'
            ),
        }
    )
    log = load(data, filename="phyphox.zip")
    assert log.meta["format"] == "phyphox" and log.meta["device"] == "samsung SM-G991B"
    assert log.mapping["acc_x"].startswith("Accelerometer.csv:")
    t_gyr = (t + 0.001)[t + 0.001 <= t[-1]]  # the gyroscope's times, inside the acc's span
    expected = np.column_stack([np.interp(t_gyr, t, f[:, i]) for i in range(3)])
    assert_allclose(log.acc, expected, atol=1e-9)
    assert_allclose(np.median(np.linalg.norm(log.acc, axis=1)), G0, rtol=0.02)
    assert any("Linear Acceleration" in w and "not a specific force" in w for w in log.warnings)


def test_phyphox_single_file_linear_acceleration_is_flagged_and_not_used() -> None:
    t, f, g, u, gyr, _ = _motion()
    text = _phyphox(t, "Linear Acceleration", "m/s^2", u)
    log_text = text.splitlines()
    gyro = _phyphox(t, "Gyroscope", "rad/s", gyr).splitlines()
    merged = [log_text[0] + "," + ",".join(gyro[0].split(",")[1:4])]
    merged += [
        a + "," + ",".join(b.split(",")[1:4]) for a, b in zip(log_text[1:], gyro[1:], strict=True)
    ]
    log = load(("\n".join(merged) + "\n").encode(), filename="Raw Data.csv")
    assert log.meta["format"] == "phyphox"
    assert log.acc is None and log.gyr is not None
    assert any(
        "linear acceleration (gravity removed) is not a specific force" in w for w in log.warnings
    )
