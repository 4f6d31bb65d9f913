"""Text layouts real devices write: headerless files, comment styles, note rows, line endings,
duplicate rows; and units decided from the data. Every file is generated here from the layout
its tool documents."""

from __future__ import annotations

import math

import numpy as np
import pytest
from numpy.testing import assert_allclose

from imulab.errors import InputError
from imulab.io.export import to_csv_bytes
from imulab.io.loader import load

G0 = 9.80665
DEG = math.pi / 180.0


def _rocking(n: int = 2000, rate: float = 100.0, amp_deg: float = 30.0, seed: int = 0):
    """A board rocking about its x axis: t (s), acc (m/s^2, specific force), gyr (rad/s).

    theta(t) = A sin(2 pi 0.3 t); gravity in the body frame is g (0, sin theta, cos theta) and
    the body rate (theta', 0, 0): a closed form the gyroscope and accelerometer agree on.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(n) / rate
    w = 2 * math.pi * 0.3
    theta = amp_deg * DEG * np.sin(w * t)
    dtheta = amp_deg * DEG * w * np.cos(w * t)
    acc = G0 * np.column_stack([np.zeros(n), np.sin(theta), np.cos(theta)])
    acc += 0.01 * rng.standard_normal((n, 3))
    gyr = np.column_stack([dtheta, np.zeros(n), np.zeros(n)]) + 0.002 * rng.standard_normal((n, 3))
    return t, acc, gyr


def _csv(header: str, table: np.ndarray, sep: str = ",", fmt: str = "{:.9g}") -> bytes:
    lines = [header] if header else []
    lines += [sep.join(fmt.format(v) for v in row) for row in table]
    return ("\n".join(lines) + "\n").encode()


# -- units decided from the data ---------------------------------------------------------------


def test_serial_log_in_g_and_deg_per_s_is_converted_with_warnings() -> None:
    t, acc, gyr = _rocking()
    data = _csv(
        "time,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z", np.column_stack([t, acc / G0, gyr / DEG])
    )
    log = load(data, filename="mpu6050.csv")
    assert log.units["acc"] == "g" and log.units["gyr"] == "deg/s"
    assert_allclose(log.acc, acc, rtol=1e-6, atol=1e-6)
    assert_allclose(log.gyr, gyr, rtol=1e-6, atol=1e-7)
    joined = " ".join(log.warnings)
    assert "--units acc=" in joined and "--units gyr=" in joined
    assert "integrated tilt" in joined  # the gyro decision says what it measured


def test_rad_per_s_gyro_stays_rad_per_s() -> None:
    t, acc, gyr = _rocking(seed=1)
    log = load(_csv("t,Ax,Ay,Az,Gx,Gy,Gz", np.column_stack([t, acc, gyr])), filename="x.csv")
    assert log.units["acc"] == "m/s^2" and log.units["gyr"] == "rad/s"
    assert_allclose(log.gyr, gyr, rtol=1e-6, atol=1e-8)


def test_arduino_millis_in_a_t_column_is_read_as_ms() -> None:
    t, acc, gyr = _rocking(seed=2)
    table = np.column_stack([np.round(t * 1000), acc / G0, gyr / DEG])
    log = load(_csv("t,Ax,Ay,Az,Gx,Gy,Gz", table, fmt="{:.8g}"), filename="serial.csv")
    assert log.units == {"t": "ms", "acc": "g", "gyr": "deg/s"}
    assert_allclose(log.rate, 100.0, rtol=1e-9)


def test_static_gyro_in_deg_per_s_from_its_bias_and_mg_accelerometer() -> None:
    rng = np.random.default_rng(2)
    n = 1000
    t = np.arange(n) / 100.0
    acc_mg = np.array([10.0, -20.0, 1000.0]) + 2.0 * rng.standard_normal((n, 3))
    gyr_dps = np.array([1.5, -2.0, 0.8]) + 0.05 * rng.standard_normal((n, 3))
    log = load(_csv("t,ax,ay,az,gx,gy,gz", np.column_stack([t, acc_mg, gyr_dps])))
    assert log.units["acc"] == "mg" and log.units["gyr"] == "deg/s"
    assert_allclose(np.median(np.linalg.norm(log.acc, axis=1)), 1.0002 * G0, rtol=2e-3)


def test_static_calibrated_gyro_in_deg_per_s_from_its_noise() -> None:
    # An MPU-6050 at rest after calibration: bias 0.2 deg/s, noise 0.05 deg/s per sample at
    # 100 Hz. Read as rad/s that noise would be 13x the most a MEMS gyroscope has.
    rng = np.random.default_rng(14)
    n = 3000
    t = np.arange(n) / 100.0
    acc_g = np.array([0.0, 0.0, 1.0]) + 0.002 * rng.standard_normal((n, 3))
    gyr_dps = np.array([0.2, -0.1, 0.15]) + 0.05 * rng.standard_normal((n, 3))
    log = load(
        _csv("time,acc_x,acc_y,acc_z,gyro_x,gyro_y,gyro_z", np.column_stack([t, acc_g, gyr_dps]))
    )
    assert log.units["acc"] == "g" and log.units["gyr"] == "deg/s"
    assert any("noise at rest" in w for w in log.warnings)
    assert_allclose(np.median(np.linalg.norm(log.acc, axis=1)), G0, rtol=1e-3)


def test_undecidable_gyro_unit_says_so_and_names_the_option() -> None:
    rng = np.random.default_rng(3)
    n = 500
    t = np.arange(n) / 100.0
    acc = np.array([0.0, 0.0, G0]) + 0.01 * rng.standard_normal((n, 3))
    gyr = 0.001 * rng.standard_normal((n, 3))
    log = load(_csv("t,ax,ay,az,gx,gy,gz", np.column_stack([t, acc, gyr])))
    assert log.units["gyr"] == "rad/s"
    assert any(
        "cannot tell the gyroscope's unit" in w and "--units gyr=" in w for w in log.warnings
    )


def test_magnetometer_in_gauss_from_its_norm_is_labelled_ut_after_conversion() -> None:
    rng = np.random.default_rng(4)
    n = 200
    t = np.arange(n) / 50.0
    mag_gauss = np.array([0.2, 0.0, -0.4]) + 0.002 * rng.standard_normal((n, 3))
    log = load(_csv("t,mx,my,mz", np.column_stack([t, mag_gauss])))
    assert log.units["mag"] == "gauss"
    assert_allclose(log.mag, mag_gauss * 100.0, rtol=1e-7)
    assert b"# units: t=s mag=uT" in to_csv_bytes(log)  # the export labels what it holds


def test_accelerometer_in_raw_counts_is_refused_with_the_option() -> None:
    rng = np.random.default_rng(5)
    n = 300
    t = np.arange(n) / 100.0
    counts = np.array([0.0, 0.0, 16384.0]) + 20 * rng.standard_normal((n, 3))
    log = load(_csv("t,ax,ay,az", np.column_stack([t, counts])))
    assert any(
        "cannot tell the accelerometer's unit" in w and "--units acc=" in w for w in log.warnings
    )


# -- headerless files --------------------------------------------------------------------------


def test_headerless_columns_by_name_with_skips() -> None:
    t, acc, gyr = _rocking(300)
    table = np.column_stack([t, np.arange(300), acc, gyr])
    mapping = {"columns": ["t", "_", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]}
    log = load(_csv("", table), mapping=mapping, filename="dump.csv")
    assert log.n == 300
    assert_allclose(log.acc, acc, rtol=1e-8)
    with pytest.raises(InputError, match="--columns"):
        load(_csv("", table), filename="dump.csv")  # 8 fields: no known layout, names the option
    with pytest.raises(InputError, match="names 3 columns but line 1 has 8 fields"):
        load(_csv("", table), mapping={"columns": ["t", "a", "b"]})


def test_android_streaming_layout_with_sensor_ids_and_blank_lines() -> None:
    t, acc, gyr = _rocking(400)
    t = t + 683432.72989  # seconds since boot
    mag = np.tile([20.0, -5.0, -40.0], (400, 1))
    rows = []
    for i in range(400):
        cells = [
            f"{t[i]:.5f}",
            "3",
            *map(str, acc[i]),
            "4",
            *map(str, gyr[i]),
            "5",
            *map(str, mag[i]),
        ]
        rows.append(", ".join(cells))
        rows.append("   ")  # the apps put whitespace-only lines between rows
    log = load(("\n".join(rows) + "\n").encode(), filename="stream.csv")
    assert log.n == 400 and log.sensors() == ("acc", "gyr", "mag")
    assert_allclose(log.acc, acc, rtol=1e-9)
    assert_allclose(log.gyr, gyr, rtol=1e-9)
    assert_allclose(log.rate, 100.0, rtol=1e-6)
    assert any("Android streaming" in w for w in log.warnings)


def test_android_streaming_rows_with_and_without_a_gps_fix() -> None:
    t, acc, gyr = _rocking(300)
    rows = []
    for i in range(300):
        cells = [f"{683432.72989 + t[i]:.5f}"]
        if i % 50 == 0:
            cells += ["1", "52.5", "13.4", "34.0"]  # a GPS fix now and then
        cells += ["3", *map(str, acc[i]), "4", *map(str, gyr[i])]
        if i == 7:
            cells = cells[:5]  # a row with the accelerometer only
        rows.append(", ".join(cells))
    log = load(("\n".join(rows) + "\n").encode(), filename="stream.csv")
    assert log.n == 299 and log.sensors() == ("acc", "gyr")
    assert_allclose(log.acc, np.delete(acc, 7, axis=0), rtol=1e-9)
    assert any("1 rows without all of those sensors dropped" in w for w in log.warnings)


def test_headerless_nanosecond_dump() -> None:
    t, acc, gyr = _rocking(500)
    t_ns = 1_600_000_000_000_000_000 + np.round(t * 1e9).astype(np.int64)
    lines = [
        ",".join([str(ts), *(f"{v:.9g}" for v in (*a, *g))])
        for ts, a, g in zip(t_ns, acc, gyr, strict=True)
    ]
    log = load(("\n".join(lines) + "\n").encode(), filename="imu.csv")
    assert log.units["t"] == "ns"
    assert_allclose(log.t, t, atol=1e-9)
    assert_allclose(log.acc, acc, rtol=1e-8)


# -- comments, notes, line endings, duplicates -------------------------------------------------


def test_percent_and_slash_comment_lines() -> None:
    t, acc, gyr = _rocking(200)
    body = _csv("t,acc_x,acc_y,acc_z", np.column_stack([t, acc])).decode()
    text = "% NXP Sensor Fusion log\n% rate 100 Hz\n// exported\n" + body
    log = load(text.encode(), filename="nxp.csv")
    assert log.n == 200
    assert any("3 comment lines" in w for w in log.warnings)


def test_euroc_saved_from_a_spreadsheet_with_note_rows() -> None:
    t, acc, gyr = _rocking(300, rate=200.0)
    t_ns = 1_403_636_579_758_555_392 + np.round(t * 1e9).astype(np.int64)
    header = (
        "#timestamp [ns],w_RS_S_x [rad s^-1],w_RS_S_y [rad s^-1],w_RS_S_z [rad s^-1],"
        "a_RS_S_x [m s^-2],a_RS_S_y [m s^-2],a_RS_S_z [m s^-2]"
    )
    rows = [
        ",".join([str(a), *(f"{v:.9g}" for v in (*g, *c))])
        for a, g, c in zip(t_ns, gyr, acc, strict=True)
    ]
    text = "\r\n".join([header, *rows, ",,,,,,", "Step: 0.005 = 1/200,,,,,,"]) + "\r\n"
    log = load(text.encode(), filename="data.csv")
    assert log.n == 300
    assert_allclose(log.rate, 200.0, rtol=1e-6)
    assert any("2 note rows after the data ignored" in w for w in log.warnings)


def test_cr_only_line_endings() -> None:
    t, acc, _ = _rocking(100)
    data = _csv("t,acc_x,acc_y,acc_z", np.column_stack([t, acc])).replace(b"\n", b"\r")
    log = load(data)
    assert log.n == 100 and any("CR-only" in w for w in log.warnings)


def test_ximu3_exact_duplicate_rows_are_dropped_with_a_count() -> None:
    t, acc, gyr = _rocking(400)
    table = np.column_stack([t, gyr / DEG, acc / G0])
    dup = np.insert(table, [50, 51, 200], table[[50, 51, 200]], axis=0)  # 3 rows written twice
    header = (
        "Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),"
        "Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)"
    )
    log = load(_csv(header, dup, fmt="{:.17g}"), filename="x-imu3.csv")
    assert log.n == 400
    assert any("dropped 3 exact duplicate rows" in w for w in log.warnings)
    assert_allclose(log.gyr, gyr, rtol=1e-12, atol=1e-15)


def test_repeated_time_with_other_values_names_the_fix() -> None:
    t, acc, _ = _rocking(100)
    t[40] = t[39]
    with pytest.raises(
        InputError, match=r"time repeats at line 42 with other values .*--rate HZ --map t="
    ):
        load(_csv("t,acc_x,acc_y,acc_z", np.column_stack([t, acc])))
    log = load(
        _csv("t,acc_x,acc_y,acc_z", np.column_stack([t, acc])), mapping={"t": None, "rate": 100.0}
    )
    assert log.n == 100 and log.units["t"] == "none"


# -- motion, ROS stamps ------------------------------------------------------------------------


def test_a_vibrating_log_that_never_rests_is_flagged() -> None:
    rng = np.random.default_rng(8)
    n, rate = 20000, 200.0  # 100 s of a multirotor in flight: vibration in every window
    t = np.arange(n) / rate
    acc = np.array([0.0, 0.0, G0]) + 1.5 * rng.standard_normal((n, 3))
    gyr = 0.2 * rng.standard_normal((n, 3))
    log = load(_csv("t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z", np.column_stack([t, acc, gyr])))
    assert any("never rests: the acc" in w for w in log.warnings)
    assert any("never rests: the gyr" in w for w in log.warnings)
    static = np.column_stack([t, np.array([0, 0, G0]) + 0.02 * acc / 1.5, 0.005 * gyr])
    log = load(_csv("t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z", static))
    assert not any("never rests" in w for w in log.warnings)


def test_rostopic_echo_takes_the_header_stamp_over_the_recording_time() -> None:
    n = 200
    stamp = 1_600_000_000_000_000_000 + np.arange(n, dtype=np.int64) * 100_000_000  # 10 Hz
    recorded = stamp[::2].repeat(2) + 5_000_000  # the bag's time: messages arrive in pairs
    recorded[1::2] += 1_000  # strictly increasing, at about 5 Hz bursts
    header = "%time,field.header.seq,field.header.stamp,field.header.frame_id,"
    header += "field.angular_velocity.x,field.angular_velocity.y,field.angular_velocity.z"
    rng = np.random.default_rng(9)
    gyr = 0.01 * rng.standard_normal((n, 3))
    lines = [header]
    for i in range(n):
        cells = [str(recorded[i]), str(i), str(stamp[i]), "imu", *(f"{v:.9g}" for v in gyr[i])]
        lines.append(",".join(cells))
    log = load(("\n".join(lines) + "\n").encode(), filename="imu.csv")
    assert log.mapping["t"] == "field.header.stamp"
    assert_allclose(log.rate, 10.0, rtol=1e-9)


def test_header_columns_is_the_loaders_reader_on_the_head(tmp_path) -> None:
    import gzip

    from imulab.io.loader import header_columns

    t, acc, gyr = _rocking(3000)
    data = _csv(
        "% logger v2\nTime (s),Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)",
        np.column_stack([t, acc / G0]),
    )
    path = tmp_path / "log.csv.gz"
    path.write_bytes(gzip.compress(data))
    assert header_columns(path, limit=4096) == [
        "Time (s)",
        "Accelerometer X (g)",
        "Accelerometer Y (g)",
        "Accelerometer Z (g)",
    ]
    zipped = tmp_path / "x.zip"
    zipped.write_bytes(b"PK\x03\x04" + b"\0" * 100)
    assert header_columns(zipped) == []


@pytest.mark.parametrize("cell", ['"2"', "NA", "nan", "null"])
def test_headerless_rows_with_a_quoted_number_or_a_null_are_refused_with_the_hint(cell) -> None:
    """A cell the number test accepts but float() does not (quotes, null tokens) used to escape
    as a ValueError (found by the property test on ``0.0 0.0 "2"``)."""
    body = f"0.0 0.0 {cell}\n1.0 2.0 3.0\n".encode()
    with pytest.raises(InputError, match="not a known headerless layout.*--columns"):
        load(body, filename="gen.csv")


def test_headerless_raw_dump_with_quoted_numbers_is_read() -> None:
    t, acc, gyr = _rocking(300)
    lines = [
        ",".join(f'"{v:.9g}"' for v in (ts, *a, *g)) for ts, a, g in zip(t, acc, gyr, strict=True)
    ]
    log = load(("\n".join(lines) + "\n").encode(), filename="dump.csv")
    assert_allclose(log.t, t, atol=1e-9)
    assert_allclose(log.acc, acc, rtol=1e-8)
    assert_allclose(log.gyr, gyr, rtol=1e-8)
