"""The loader on files written here in every header dialect it claims to read, and on bad input."""

from __future__ import annotations

import gzip
import io
import math
from pathlib import Path

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

from imulab.errors import InputError
from imulab.io.loader import MIN_SAMPLES, load

G0 = 9.80665
DEG = math.pi / 180.0
N = 120
RATE = 100.0


def _truth(seed: int = 0, n: int = N) -> dict[str, np.ndarray]:
    """SI signals: t (s), acc (m/s^2, gravity on z), gyr (rad/s), mag (uT), q (unit, wxyz)."""
    rng = np.random.default_rng(seed)
    q = rng.standard_normal((n, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    return {
        "t": np.arange(n) / RATE,
        "acc": rng.normal(0.0, 0.3, (n, 3)) + [0.0, 0.0, G0],
        "gyr": rng.normal(0.0, 0.5, (n, 3)),
        "mag": rng.normal(0.0, 5.0, (n, 3)) + [20.0, 0.0, -40.0],
        "q": q,
    }


def _write(path: Path, header: list[str], columns: list[np.ndarray], sep: str = ",") -> Path:
    rows = np.column_stack(columns)
    lines = [sep.join(header)]
    lines += [sep.join(repr(float(v)) for v in row) for row in rows]
    path.write_text("\n".join(lines) + "\n", encoding="utf-8")
    return path


def _axes(prefix: str, suffix: str = "", letters: str = "xyz") -> list[str]:
    return [f"{prefix}{a}{suffix}" for a in letters]


def _check_sensors(log, truth, sensors=("acc", "gyr", "mag"), rtol=1e-12) -> None:
    assert log.n == N
    assert_allclose(log.t, truth["t"], rtol=rtol, atol=1e-12)
    assert log.t[0] == 0.0
    assert_allclose(log.rate, RATE, rtol=1e-9)
    for s in sensors:
        assert_allclose(log.sensor(s), truth[s], rtol=rtol, atol=1e-12, err_msg=s)
    for s in {"acc", "gyr", "mag"} - set(sensors):
        assert log.sensor(s) is None


# -- dialects ---------------------------------------------------------------------------------


def test_imulab_layout_with_reference_and_movement(tmp_path: Path) -> None:
    tr = _truth()
    tr["q"][5:9] = np.nan  # BROAD has NaN rows where the optical reference was lost
    movement = (np.arange(N) % 3 == 0).astype(float)
    header = ["t", *_axes("acc_"), *_axes("gyr_"), *_axes("mag_"), "qw", "qx", "qy", "qz"]
    path = _write(
        tmp_path / "log.csv",
        [*header, "movement"],
        [tr["t"], tr["acc"], tr["gyr"], tr["mag"], tr["q"], movement],
    )
    log = load(path)
    _check_sensors(log, tr)
    assert_array_equal(log.q_ref, tr["q"])  # exact: repr floats, no renormalization
    assert_array_equal(log.movement, movement == 1.0)
    assert log.movement.dtype == bool
    assert log.units == {"t": "s", "acc": "m/s^2", "gyr": "rad/s", "mag": "uT"}
    assert log.mapping["acc_x"] == "acc_x" and log.mapping["qw"] == "qw"
    assert any("missing (NaN) in 4 of 120 rows" in w for w in log.warnings)
    assert log.source == "log.csv"


def test_xio_fusion_units_are_converted(tmp_path: Path) -> None:
    tr = _truth(1)
    header = [
        "Time (s)",
        *_axes("Gyroscope ", " (deg/s)", "XYZ"),
        *_axes("Accelerometer ", " (g)", "XYZ"),
        *_axes("Magnetometer ", " (uT)", "XYZ"),
    ]
    cols = [tr["t"], tr["gyr"] / DEG, tr["acc"] / G0, tr["mag"]]
    log = load(_write(tmp_path / "sensor_data.csv", header, cols))
    _check_sensors(log, tr, rtol=1e-13)
    assert log.units == {"t": "s", "acc": "g", "gyr": "deg/s", "mag": "uT"}
    assert log.mapping["gyr_x"] == "Gyroscope X (deg/s)"
    assert any("acc converted from g to m/s^2 (x 9.80665)" in w for w in log.warnings)
    assert any("gyr converted from deg/s to rad/s" in w for w in log.warnings)


@pytest.mark.parametrize("sep", [",", "\t"], ids=["comma", "tab"])
def test_phyphox(tmp_path: Path, sep: str) -> None:
    tr = _truth(2)
    header = [
        "Time (s)",
        *_axes("Acceleration ", " (m/s^2)"),
        *_axes("Gyroscope ", " (rad/s)"),
        *_axes("Magnetic field ", " (µT)"),
    ]
    log = load(
        _write(tmp_path / "phyphox.csv", header, [tr["t"], tr["acc"], tr["gyr"], tr["mag"]], sep)
    )
    _check_sensors(log, tr)
    assert log.units["mag"] == "uT"


def test_euroc_hash_header_and_integer_nanoseconds(tmp_path: Path) -> None:
    tr = _truth(3)
    t0 = 1403636579758555392  # a real EuRoC epoch in ns; needs int64 to stay exact
    t_ns = t0 + np.arange(N, dtype=np.int64) * 10_000_000
    header = "#timestamp [ns]," + ",".join(_axes("w_RS_S_", " [rad s^-1]", "xyz"))
    header += "," + ",".join(_axes("a_RS_S_", " [m s^-2]", "xyz"))
    lines = [header]
    for i in range(N):
        vals = ",".join(repr(float(v)) for v in (*tr["gyr"][i], *tr["acc"][i]))
        lines.append(f"{t_ns[i]},{vals}")
    path = tmp_path / "data.csv"
    path.write_text("\n".join(lines) + "\n")
    log = load(path)
    _check_sensors(log, tr, sensors=("acc", "gyr"))
    assert_array_equal(log.t, np.arange(N) * 10_000_000 * 1e-9)
    assert log.units["t"] == "ns" and log.mapping["t"] == "#timestamp [ns]"


def test_px4_sensor_combined_microseconds_and_gauss(tmp_path: Path) -> None:
    tr = _truth(4)
    t_us = 25_000_000 + np.arange(N) * 10_000
    header = [
        "timestamp",
        *(f"gyro_rad[{i}]" for i in range(3)),
        "gyro_integral_dt",
        "accelerometer_timestamp_relative",
        *(f"accelerometer_m_s2[{i}]" for i in range(3)),
        "accelerometer_integral_dt",
        *(f"magnetometer_ga[{i}]" for i in range(3)),
    ]
    ones = np.ones(N)
    cols = [t_us, tr["gyr"], 4000 * ones, 0 * ones, tr["acc"], 4000 * ones, tr["mag"] / 100.0]
    log = load(_write(tmp_path / "sensor_combined.csv", header, cols))
    # PX4 writes the FRD body frame: the loader turns it into FLU (x, -y, -z).
    flu = {**tr, **{s: tr[s] * [1.0, -1.0, -1.0] for s in ("acc", "gyr", "mag")}}
    _check_sensors(log, flu, rtol=1e-13)
    assert log.meta["format"] == "px4-csv" and log.meta["frame"] == "ned"
    assert log.units["t"] == "us" and log.units["mag"] == "gauss"
    assert any("read as us from its median step" in w for w in log.warnings)
    assert log.mapping["gyr_z"] == "gyro_rad[2]"


def test_ros_rostopic_echo_quaternion_order(tmp_path: Path) -> None:
    tr = _truth(5)
    t_ns = 1_600_000_000_000_000_000 + np.arange(N, dtype=np.int64) * 10_000_000
    header = ["%time", "field.header.seq", "field.header.stamp", "field.header.frame_id"]
    header += [f"field.orientation.{a}" for a in "xyzw"]
    header += [f"field.orientation_covariance{i}" for i in range(9)]
    header += [f"field.angular_velocity.{a}" for a in "xyz"]
    header += [f"field.linear_acceleration.{a}" for a in "xyz"]
    lines = [",".join(header)]
    for i in range(N):
        q = tr["q"][i]
        cells = [str(t_ns[i]), str(i), str(t_ns[i]), "imu_link"]
        cells += [repr(float(v)) for v in (q[1], q[2], q[3], q[0])]  # x, y, z, w
        cells += ["0"] * 9
        cells += [repr(float(v)) for v in (*tr["gyr"][i], *tr["acc"][i])]
        lines.append(",".join(cells))
    path = tmp_path / "imu.csv"
    path.write_text("\n".join(lines) + "\n")
    log = load(path)
    _check_sensors(log, tr, sensors=("acc", "gyr"))
    assert_array_equal(log.q_ref, tr["q"])  # reordered to w, x, y, z
    assert log.mapping["qw"] == "field.orientation.w"
    assert log.mapping["t"] == "field.header.stamp"  # the sensor's time, not the recording's
    assert any("not '%time'" in w for w in log.warnings)
    assert log.units["t"] == "ns"


def test_ros_without_orientation_is_not_an_error(tmp_path: Path) -> None:
    tr = _truth(5)
    header = ["%time", *(f"field.orientation.{a}" for a in "xyzw")]
    header += [f"field.angular_velocity.{a}" for a in "xyz"]
    cols = [np.arange(N) * 10_000_000 + 10**15, np.zeros((N, 4)), tr["gyr"]]
    log = load(_write(tmp_path / "imu.csv", header, cols))
    assert log.q_ref is None and "qw" not in log.mapping
    assert any("all zero" in w for w in log.warnings)


@pytest.mark.parametrize(
    ("acc", "gyr", "mag", "time"),
    [
        (["ax", "ay", "az"], ["gx", "gy", "gz"], ["mx", "my", "mz"], "t"),
        (["AccX", "AccY", "AccZ"], ["GyroX", "GyroY", "GyroZ"], ["MagX", "MagY", "MagZ"], "Time"),
        (_axes("accel_"), _axes("gyro_"), _axes("magnetometer_"), "timestamp"),
        (_axes("ACC ", letters="XYZ"), _axes("Gyr_"), _axes("Mag_"), "TIME"),
    ],
    ids=["ax", "AccX", "accel_x", "mixed-case"],
)
def test_common_short_spellings(tmp_path: Path, acc, gyr, mag, time) -> None:
    tr = _truth(6)
    log = load(
        _write(
            tmp_path / "x.csv", [time, *acc, *gyr, *mag], [tr["t"], tr["acc"], tr["gyr"], tr["mag"]]
        )
    )
    _check_sensors(log, tr)
    # No unit in the header and not the imulab layout: decided from the field norm, and said.
    assert log.units["mag"] == "uT"
    assert any("mag has no unit in the header: read as uT" in w for w in log.warnings)
    assert any("--units mag=" in w for w in log.warnings)


@pytest.mark.parametrize(
    ("suffix", "group", "unit", "factor"),
    [
        ("_g", "acc", "g", G0),
        ("_mg", "acc", "mg", G0 * 1e-3),
        ("_mps2", "acc", "m/s^2", 1.0),
        ("_dps", "gyr", "deg/s", DEG),
        ("_mdps", "gyr", "mdeg/s", DEG * 1e-3),
        ("_rads", "gyr", "rad/s", 1.0),
        ("_nT", "mag", "nT", 1e-3),
        ("_gauss", "mag", "gauss", 100.0),
        ("_mGauss", "mag", "mgauss", 0.1),
        ("_uT", "mag", "uT", 1.0),
    ],
)
def test_unit_suffixes_convert_to_si(tmp_path: Path, suffix, group, unit, factor) -> None:
    tr = _truth(7)
    names = {"acc": _axes("acc_"), "gyr": _axes("gyr_"), "mag": _axes("mag_")}
    names[group] = [n + suffix for n in names[group]]
    cols = [tr["t"], tr["acc"], tr["gyr"], tr["mag"]]
    cols[1 + ("acc", "gyr", "mag").index(group)] = tr[group] / factor
    log = load(_write(tmp_path / "u.csv", ["t", *sum(names.values(), [])], cols))
    assert log.units[group] == unit
    assert_allclose(log.sensor(group), tr[group], rtol=1e-13, atol=1e-12)
    assert_allclose(G0, 9.80665, rtol=0)  # standard gravity, CGPM 1901


@pytest.mark.parametrize(
    ("header", "scale", "unit"),
    [("time_ms", 1e3, "ms"), ("time (us)", 1e6, "us"), ("t [ns]", 1e9, "ns")],
)
def test_time_units_from_header(tmp_path: Path, header: str, scale: float, unit: str) -> None:
    tr = _truth(8)
    t = np.round(tr["t"] * scale + 5 * scale)
    log = load(_write(tmp_path / "t.csv", [header, *_axes("acc_")], [t, tr["acc"]]))
    assert log.units["t"] == unit and log.t[0] == 0.0
    assert_allclose(log.t, tr["t"], rtol=1e-12, atol=1e-12)
    assert any(f"time converted from {unit} to s" in w for w in log.warnings)


def test_time_unit_guessed_from_step(tmp_path: Path) -> None:
    tr = _truth(8)
    log = load(_write(tmp_path / "t.csv", ["time", *_axes("acc_")], [tr["t"] * 1e3, tr["acc"]]))
    assert log.units["t"] == "ms"
    assert_allclose(log.rate, RATE, rtol=1e-9)
    assert any("no unit: read as ms from its median step 10" in w for w in log.warnings)


@pytest.mark.parametrize(("step", "precision"), [(10_000, "us"), (1_000_000, "s"), (100_037, "ns")])
def test_iso_date_times_are_read_as_epoch_ns(step: int, precision: str) -> None:
    """ISO 8601 times (with or without fractions, with a Z or a space) are date-times: their
    unit is known (ns since the epoch), whatever the step; the times are exact differences."""
    n = 600
    start = np.datetime64("2024-03-01T12:00:00", "ns")
    # step: us between rows (ns when the stamps are written to the ns)
    steps = np.arange(n, dtype=np.int64) * (step * 1000 if precision != "ns" else step)
    stamps = np.datetime_as_string(start + steps.astype("timedelta64[ns]"), unit=precision)
    for style in ("T", "TZ", " "):
        text = np.char.replace(stamps, "T", " ") if style == " " else stamps
        text = np.char.add(text, "Z") if style == "TZ" else text
        rows = "".join(f"{a},0.01,0.0,9.81\n" for a in text)
        log = load(("time,acc_x,acc_y,acc_z\n" + rows).encode(), filename="iso.csv")
        assert log.units["t"] == "ns"
        assert_array_equal(log.t, steps * 1e-9)
        assert any("holds date-times: read as ns since the epoch" in w for w in log.warnings)
        assert not any("no unit" in w for w in log.warnings)


def test_quaternion_spellings(tmp_path: Path) -> None:
    tr = _truth(9)
    for names in (["q0", "q1", "q2", "q3"], ["quat_w", "quat_x", "quat_y", "quat_z"]):
        path = _write(
            tmp_path / "q.csv", ["t", *_axes("gyr_"), *names], [tr["t"], tr["gyr"], tr["q"]]
        )
        assert_array_equal(load(path).q_ref, tr["q"])
    # Sensor Logger order qz, qy, qx, qw.
    names = ["t", *_axes("gyr_"), "qz", "qy", "qx", "qw"]
    path = _write(tmp_path / "q.csv", names, [tr["t"], tr["gyr"], tr["q"][:, ::-1]])
    assert_array_equal(load(path).q_ref, tr["q"])


def test_sensor_logger_one_file_per_sensor(tmp_path: Path) -> None:
    tr = _truth(10)
    t_ns = 1_700_000_000_000_000_000 + np.arange(N, dtype=np.int64) * 10_000_000
    cols = [t_ns, tr["t"], tr["acc"][:, ::-1]]  # time, seconds_elapsed, z, y, x
    path = _write(tmp_path / "Accelerometer.csv", ["time", "seconds_elapsed", "z", "y", "x"], cols)
    log = load(path)
    assert_allclose(log.acc, tr["acc"], rtol=1e-12)
    assert log.gyr is None and log.mapping["acc_x"] == "x"


def test_whitespace_semicolon_decimal_comma_and_comments(tmp_path: Path) -> None:
    tr = _truth(11)
    header = ["t", *_axes("acc_")]
    rows = np.column_stack([tr["t"], tr["acc"]])
    text_ws = "# recorded by a test\n  " + "   ".join(header) + "\n"
    text_ws += "\n".join("  " + " \t ".join(repr(float(v)) for v in r) for r in rows) + "\n"
    log = load(text_ws.encode(), filename="ws.txt")
    assert_allclose(log.acc, tr["acc"], rtol=1e-15)
    text_sc = ";".join(header) + "\r\n"
    text_sc += "\r\n".join(";".join(f"{v:.6f}".replace(".", ",") for v in r) for r in rows)
    log = load(text_sc.encode(), filename="de.csv")
    assert_allclose(log.acc, tr["acc"], atol=1e-6)
    assert "decimal commas read as decimal points" in log.warnings
    # Comment lines at the top and in the middle of the data are skipped.
    lines = ["# a comment", "# another, with, commas", ",".join(header)]
    lines += [",".join(repr(float(v)) for v in r) for r in rows]
    lines.insert(40, "# a comment in the data, 1, 2, 3")
    log = load("\n".join(lines).encode(), filename="c.csv")
    assert_array_equal(log.acc, tr["acc"])


def test_gzip_detected_by_magic_bytes_path_bytes_and_buffer(tmp_path: Path) -> None:
    tr = _truth(12)
    plain = _write(tmp_path / "a.csv", ["t", *_axes("acc_")], [tr["t"], tr["acc"]]).read_bytes()
    packed = gzip.compress(plain)
    (tmp_path / "a.csv.gz").write_bytes(packed)
    (tmp_path / "misnamed.csv").write_bytes(packed)  # gzip without the .gz name
    for source in (
        tmp_path / "a.csv.gz",
        str(tmp_path / "misnamed.csv"),
        packed,
        io.BytesIO(packed),
    ):
        log = load(source)
        assert_array_equal(log.acc, tr["acc"])
    assert load(io.BytesIO(packed), filename="up.csv.gz").source == "up.csv.gz"


def test_explicit_mapping_overrides_detection(tmp_path: Path) -> None:
    tr = _truth(13)
    header = ["clock", "c1", "c2", "c3", "acc_x", "acc_y", "acc_z"]
    path = _write(tmp_path / "m.csv", header, [tr["t"] * 1e3, tr["gyr"] / DEG, tr["acc"] / G0])
    mapping = {
        "t": "clock",
        "gyr_x": "c1",
        "gyr_y": "c2",
        "gyr_z": "c3",
        "units": {"t": "ms", "gyr": "deg/s", "acc": "g"},
    }
    log = load(path, mapping=mapping)
    _check_sensors(log, tr, sensors=("acc", "gyr"), rtol=1e-13)
    assert log.mapping["gyr_y"] == "c2" and log.units["gyr"] == "deg/s" and log.units["t"] == "ms"
    log = load(path, mapping={**mapping, "acc_y": None})  # None drops the whole sensor
    assert log.acc is None and "acc_x" not in log.mapping and log.gyr is not None
    with pytest.raises(InputError, match="no accelerometer, gyroscope or magnetometer"):
        load(path, mapping={"t": "clock", "acc_x": None})
    with pytest.raises(InputError, match=r"column 'nope' for gyr_x is not in m.csv"):
        load(path, mapping={"gyr_x": "nope"})
    with pytest.raises(InputError, match="unknown channel 'speed'"):
        load(path, mapping={"speed": "c1"})
    with pytest.raises(InputError, match="unit 'furlong/s' for gyr"):
        load(
            path,
            mapping={
                "t": "clock",
                "gyr_x": "c1",
                "gyr_y": "c2",
                "gyr_z": "c3",
                "units": {"gyr": "furlong/s"},
            },
        )
    log = load(_write(tmp_path / "r.csv", _axes("acc_"), [tr["acc"]]), mapping={"rate": 100.0})
    assert_allclose(log.t, tr["t"], rtol=1e-12) and log.rate == pytest.approx(100.0)


def test_a_gap_is_named_as_one_and_the_jitter_is_that_between_the_gaps(tmp_path: Path) -> None:
    n = 1000
    tr = _truth(15, n)
    keep = np.ones(n, dtype=bool)
    keep[300:500] = False  # 200 samples missing: one step 201 sample periods long
    keep[700:704] = False  # 4 missing: a step of 5 periods, not more: not a gap
    rng = np.random.default_rng(1)
    t = tr["t"] + rng.uniform(-2e-3, 2e-3, n) * (np.arange(n) > 0)
    t, acc = t[keep], tr["acc"][keep]
    log = load(_write(tmp_path / "g.csv", ["Time (s)", *_axes("acc_")], [t, acc]))
    dt = np.diff(t - t[0])
    median = np.median(dt)
    long = dt > 5 * median
    assert long.sum() == 1
    (gap,) = [w for w in log.warnings if w.startswith("the time has")]
    assert gap.startswith("the time has 1 gap of more than 5 sample periods")
    assert f"the longest {dt[long][0]:.4g} s after t = {(t - t[0])[np.argmax(dt)]:.6g} s" in gap
    jitter = 100 * np.std(dt[~long]) / median  # the oracle: numpy on the steps between gaps
    assert any(
        f"timestamp jitter {jitter:.2f} % (std of dt / median dt, between" in w
        for w in log.warnings
    )


def test_a_rate_beside_a_time_column_is_not_used_and_says_so(tmp_path: Path) -> None:
    tr = _truth(16)
    path = _write(tmp_path / "r.csv", ["t", *_axes("acc_")], [tr["t"], tr["acc"]])
    log = load(path, mapping={"rate": 50.0})
    assert log.rate == pytest.approx(RATE)  # the times
    assert any(w.startswith("the rate given (50.0 Hz) is not used") for w in log.warnings)
    assert load(path, mapping={"rate": 50.0, "t": None}).rate == pytest.approx(50.0)


def test_jitter_is_reported(tmp_path: Path) -> None:
    tr = _truth(14)
    rng = np.random.default_rng(0)
    t = tr["t"] + rng.uniform(-2e-3, 2e-3, N) * (np.arange(N) > 0)
    log = load(_write(tmp_path / "j.csv", ["Time (s)", *_axes("acc_")], [t, tr["acc"]]))
    dt = np.diff(t - t[0])
    jitter = 100 * np.std(dt) / np.median(dt)
    assert any(f"timestamp jitter {jitter:.2f} %" in w for w in log.warnings)
    assert_allclose(log.rate, 1 / np.median(dt), rtol=1e-12)


def test_incomplete_last_row_is_dropped_with_a_warning(tmp_path: Path) -> None:
    tr = _truth(15)
    path = _write(tmp_path / "cut.csv", ["t", *_axes("acc_")], [tr["t"], tr["acc"]])
    path.write_text(path.read_text() + "1.2,0.1\n")
    log = load(path)
    assert log.n == N
    assert any(f"dropped the incomplete last row (line {N + 2}" in w for w in log.warnings)


# -- bad input --------------------------------------------------------------------------------


def _good_text(n: int = N) -> list[str]:
    tr = _truth(16, n)
    rows = np.column_stack([tr["t"], tr["acc"], tr["q"]])
    return ["t,acc_x,acc_y,acc_z,qw,qx,qy,qz"] + [",".join(repr(float(v)) for v in r) for r in rows]


def _load_lines(lines: list[str], name: str = "bad.csv"):
    return load(("\n".join(lines) + "\n").encode(), filename=name)


def _cell(lines: list[str], line: int, column: int, value: str) -> list[str]:
    out = list(lines)
    cells = out[line - 1].split(",")
    cells[column] = value
    out[line - 1] = ",".join(cells)
    return out


@pytest.mark.parametrize(
    ("make", "needle"),
    [
        (lambda g: [], "bad.csv: the file is empty"),
        (lambda g: ["   ", ""], "the file is empty"),
        (lambda g: ["# only a comment"], "no header line"),
        (lambda g: g[:1], r"has a header \(line 1\) but no data"),
        (lambda g: ["1,2,3", "4,5,6"], "line 1 is data, not column names"),
        (lambda g: ["foo,bar,baz", "1,2,3"] * 1, "found 'foo', 'bar', 'baz'"),
        (lambda g: _cell(g, 17, 2, "oops"), r"column 'acc_y' holds text 'oops' at line 17"),
        (lambda g: _cell(g, 9, 1, "nan"), r"column 'acc_x' is NaN or empty at line 9"),
        (lambda g: _cell(g, 12, 3, ""), r"column 'acc_z' is NaN or empty at line 12"),
        (lambda g: _cell(g, 30, 3, "inf"), r"column 'acc_z' is infinite at line 30"),
        (lambda g: g[:MIN_SAMPLES], f"{MIN_SAMPLES - 1} samples, at least {MIN_SAMPLES}"),
        (lambda g: _cell(g, 21, 0, "0.05"), r"time goes backwards at line 21"),
        (lambda g: _cell(g, 21, 0, "0.18"), r"time repeats at line 21"),
        (lambda g: _cell(g, 15, 0, "abc"), r"time column 't' holds 'abc' at line 15"),
        (lambda g: _cell(g, 15, 0, "nan"), r"time column 't' has a missing .* at line 15"),
        (lambda g: _cell(_cell(g, 8, 4, "0.9"), 8, 5, "0.9"), r"not unit norm .* at line 8"),
        (lambda g: _cell(g, 8, 5, "nan"), r"row at line 8 is partly NaN"),
        (lambda g: ["t,acc_x,acc_y,acc_z"] + g[1:], "line 2 has 8 fields but the header has 4"),
        (lambda g: [g[0].replace("acc_z", "speed")] + g[1:], "acc has axes x, y but no z column"),
        (lambda g: g[:40] + ["1.5,2,3"] + g[40:], "line 41 has 3 fields but the header has 8"),
    ],
    ids=[
        "empty",
        "blank",
        "comments-only",
        "header-only",
        "no-header",
        "no-columns",
        "text",
        "nan",
        "empty-cell",
        "inf",
        "too-short",
        "backwards",
        "duplicate",
        "text-time",
        "nan-time",
        "quat-norm",
        "quat-partial",
        "ragged",
        "partial-triad",
        "short-row",
    ],
)
def test_bad_input_names_the_problem(make, needle: str) -> None:
    with pytest.raises(InputError, match=needle) as info:
        _load_lines(make(_good_text()))
    assert "\n" not in str(info.value)


def test_quaternion_zero_rows_are_missing_but_all_zero_is_an_error() -> None:
    lines = _good_text()
    for line in (5, 6):
        for col in (4, 5, 6, 7):
            lines = _cell(lines, line, col, "0")
    log = _load_lines(lines)
    assert np.isnan(log.q_ref[3:5]).all() and not np.isnan(log.q_ref[5:]).any()
    assert any("2 all-zero quaternion rows treated as missing" in w for w in log.warnings)
    zero = [lines[0]] + [",".join(r.split(",")[:4] + ["0"] * 4) for r in lines[1:]]
    with pytest.raises(InputError, match="quaternion columns qw, qx, qy, qz are zero in every row"):
        _load_lines(zero)


def test_decimal_comma_with_comma_delimiter_is_refused() -> None:
    lines = ["t,acc_x,acc_y,acc_z"] + [f"{i},0,5,0,1,9,8" for i in range(20)]
    with pytest.raises(InputError, match=r"line 2 has 7 fields .* \(decimal commas"):
        _load_lines(lines)


def test_bad_gzip_and_missing_file(tmp_path: Path) -> None:
    packed = gzip.compress(("\n".join(_good_text()) + "\n").encode())
    with pytest.raises(InputError, match=r"cut.csv.gz: gzip data is truncated"):
        load(packed[: len(packed) // 2], filename="cut.csv.gz")
    with pytest.raises(
        InputError, match="fake.csv.gz: the name ends in .gz but the content is not gzip"
    ):
        load(b"t,acc_x\n1,2\n", filename="fake.csv.gz")
    corrupt = bytearray(packed)
    corrupt[20:30] = b"\x00" * 10
    with pytest.raises(InputError, match=r"x.gz: gzip data is (corrupt|truncated)"):
        load(bytes(corrupt), filename="x.gz")
    with pytest.raises(InputError, match="no such file") as info:
        load(tmp_path / "absent.csv")
    assert info.value.status_code == 404


def test_max_rows_limit() -> None:
    text = ("\n".join(_good_text()) + "\n").encode()
    assert load(text, max_rows=N).n == N
    with pytest.raises(InputError, match=f"{N} rows, more than the limit of {N - 1}") as info:
        load(text, max_rows=N - 1)
    assert info.value.status_code == 413


def test_unit_conflict_and_unknown_units() -> None:
    lines = _good_text()
    head = lines[0].replace("acc_x", "acc_x (g)").replace("acc_y", "acc_y (m/s^2)")
    with pytest.raises(InputError, match="acc columns disagree on their unit"):
        _load_lines([head] + lines[1:])
    head = lines[0].replace("acc_x", "acc_x (furlong)").replace("acc_y", "acc_y (furlong)")
    head = head.replace("acc_z", "acc_z (furlong)")
    with pytest.raises(InputError, match="acc unit 'furlong' is not one of m/s\\^2, g, mg"):
        _load_lines([head] + lines[1:])


def test_multi_member_gzip_and_decompression_limit() -> None:
    text = ("\n".join(_good_text()) + "\n").encode()
    two = gzip.compress(text[:100]) + gzip.compress(text[100:])  # concatenated gzip members
    assert load(two).n == N
    bomb = gzip.compress(text + b"\n" * 5_000_000)
    with pytest.raises(InputError, match="decompresses to more than .* bytes") as info:
        load(bomb, max_rows=N)
    assert info.value.status_code == 413


def test_latin1_header_and_unit_comment(tmp_path: Path) -> None:
    tr = _truth(17)
    header = "Time (s),Magnetic field x (\xb5T),Magnetic field y (\xb5T),Magnetic field z (\xb5T)"
    rows = [",".join(repr(float(v)) for v in r) for r in np.column_stack([tr["t"], tr["mag"]])]
    path = tmp_path / "latin1.csv"
    path.write_bytes(("\n".join([header, *rows]) + "\n").encode("latin-1"))
    log = load(path)
    assert log.units["mag"] == "uT" and log.mapping["mag_x"] == "Magnetic field x (\xb5T)"
    text = "# units: mag=gauss, t=ms\nt,mag_x,mag_y,mag_z\n"
    text += "\n".join(
        ",".join(repr(float(v)) for v in (1e3 * t, *m / 100))
        for t, m in zip(tr["t"], tr["mag"], strict=True)
    )
    log = load(text.encode())
    assert log.units["mag"] == "gauss" and log.units["t"] == "ms"
    assert_allclose(log.mag, tr["mag"], rtol=1e-13)
    assert_allclose(log.t, tr["t"], rtol=1e-12, atol=1e-15)


def test_utf16_and_bom_and_prose_comment_before_headerless_data() -> None:
    text = "\n".join(_good_text()) + "\n"
    for encoded in (text.encode("utf-16"), text.encode("utf-8-sig")):
        assert load(encoded).n == N
    headerless = "# recorded on 2020-01-01\n" + "\n".join(_good_text()[1:])
    with pytest.raises(InputError, match="no header line: line 2 is data"):
        load(headerless.encode())


def test_public_names() -> None:
    import imulab
    from imulab.io.export import write_csv

    assert imulab.load is load and imulab.write_csv is write_csv


def test_movement_as_booleans_and_bad_movement() -> None:
    lines = [
        r + ("," + ("true" if i % 2 else "False") if i else ",movement")
        for i, r in enumerate(_good_text())
    ]
    log = _load_lines(lines)
    assert_array_equal(log.movement, np.arange(N) % 2 == 0)
    lines[7] = lines[7].rsplit(",", 1)[0] + ",0.5"
    with pytest.raises(InputError, match=r"column 'movement' must be 0 or 1, not '0.5' at line 8"):
        _load_lines(lines)


def test_mapped_column_keeps_its_header_unit(tmp_path: Path) -> None:
    tr = _truth(18)
    header = ["Zeit (ms)", "Dreh X (deg/s)", "Dreh Y (deg/s)", "Dreh Z (deg/s)"]
    path = _write(tmp_path / "de.csv", header, [tr["t"] * 1e3, tr["gyr"] / DEG])
    mapping = {"t": header[0], "gyr_x": header[1], "gyr_y": header[2], "gyr_z": header[3]}
    log = load(path, mapping=mapping)
    assert log.units["gyr"] == "deg/s" and log.units["t"] == "ms"
    assert_allclose(log.gyr, tr["gyr"], rtol=1e-13)
    assert_allclose(log.t, tr["t"], rtol=1e-12, atol=1e-15)


def _static_tilted_log(n: int = 400) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """t, acc (specific force at rest, m/s^2) and the true wxyz orientation, a 20 deg roll."""
    from imulab.core.quaternion import from_axis_angle, qrotate_inv

    q = np.tile(from_axis_angle([1.0, 0.0, 0.0], np.radians(20.0)), (n, 1))
    acc = qrotate_inv(q, np.tile([0.0, 0.0, 9.80665], (n, 1)))
    return np.arange(n) / 100.0, acc, q


def test_quaternion_written_xyzw_under_wxyz_headers_is_reordered(tmp_path: Path) -> None:
    # Oracle: at rest R(q) a / |a| = up (ENU). Written in the wrong order, only the reordered
    # columns satisfy it; written right, nothing changes and no warning is raised.
    t, acc, q = _static_tilted_log()
    header = ["t", *_axes("acc_"), "qw", "qx", "qy", "qz"]
    good = load(_write(tmp_path / "good.csv", header, [t, *acc.T, *q.T]))
    assert_allclose(good.q_ref, q, rtol=0, atol=1e-12)
    assert not any("x, y, z, w" in w for w in good.warnings)
    xyzw = q[:, [1, 2, 3, 0]]
    bad = load(_write(tmp_path / "xyzw.csv", header, [t, *acc.T, *xyzw.T]))
    assert_allclose(bad.q_ref, q, rtol=0, atol=1e-12)
    assert any("x, y, z, w order" in w and "reordered" in w for w in bad.warnings)


def test_reference_that_does_not_line_up_with_gravity_is_flagged(tmp_path: Path) -> None:
    from imulab.core.quaternion import qconj

    t, acc, q = _static_tilted_log()
    header = ["t", *_axes("acc_"), "qw", "qx", "qy", "qz"]
    # earth-to-sensor quaternions (the conjugate) tilt the wrong way: flagged, not changed
    log = load(_write(tmp_path / "conj.csv", header, [t, *acc.T, *qconj(q).T]))
    assert_allclose(log.q_ref, qconj(q), rtol=0, atol=1e-12)
    assert any("does not line up gravity" in w for w in log.warnings)


def test_fullwidth_column_names_are_read_as_ascii_by_the_loader() -> None:
    # the CLI's path (no service layer): "ａｃｃ_x" is NFKC acc_x; a Cyrillic look-alike is not
    rng = np.random.default_rng(3)
    acc = rng.normal(0.0, 0.05, (300, 3)) + [0.0, 0.0, 9.81]
    gyr = rng.normal(0.0, 0.01, (300, 3))
    full = "\uff41\uff43\uff43"
    header = f"t,{full}_x,{full}_y,{full}_z,gyr_x,gyr_y,gyr_z,\u0430cc_q"
    rows = [",".join(f"{v:.9g}" for v in (i / 100.0, *acc[i], *gyr[i], 0.0)) for i in range(300)]
    log = load(("\n".join([header, *rows]) + "\n").encode(), filename="fw.csv")
    assert log.sensors() == ("acc", "gyr")
    assert_allclose(log.acc, acc, rtol=1e-8)
    assert log.mapping["acc_x"] == f"{full}_x"
    assert any(f"{full}_x" in w and "read as 'acc_x'" in w for w in log.warnings)


def test_messages_name_the_real_problem(tmp_path: Path) -> None:
    """A rate given as text names the type; gzip inside gzip is named; a repeated time shows
    its value as written (shortest digits), not 17 of them."""
    import gzip

    tr = _truth(17)
    path = _write(tmp_path / "n.csv", _axes("acc_"), [tr["acc"]])
    with pytest.raises(InputError, match=r"a JSON number, not a str\), got '100'"):
        load(path, mapping={"rate": "100"})
    twice = tmp_path / "twice.csv.gz"
    twice.write_bytes(gzip.compress(gzip.compress(path.read_bytes())))
    with pytest.raises(InputError, match="compressed twice"):
        load(twice)
    t = np.round(tr["t"], 2)
    t[50] = t[49]
    rep = _write(tmp_path / "rep.csv", ["t", *_axes("acc_")], [t, tr["acc"]])
    with pytest.raises(InputError, match=r"t = 0\.49 after 0\.49\)"):
        load(rep)
