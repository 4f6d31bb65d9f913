"""PX4 ULog: a log written by the test from a simulation with known truth, and the shared sample."""

from __future__ import annotations

import struct
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal

sys.path.insert(0, str(Path(__file__).parent))
from ulogfiles import write_ulog  # noqa: E402

from imulab.core.frames import Q_FRD_TO_FLU, Q_NED_TO_ENU, frd_to_flu  # noqa: E402
from imulab.core.quaternion import qconj, qmul, qrotate_inv  # noqa: E402
from imulab.errors import InputError  # noqa: E402
from imulab.io.formats import LoadOptions, detect  # noqa: E402
from imulab.io.formats import ulog as ul  # noqa: E402
from imulab.io.loader import load  # noqa: E402
from imulab.resources import shared_data_dir  # noqa: E402
from imulab.sim import simulate  # noqa: E402

RATE = 200.0
STEP_US = 5000
T0_US = 1_000_000
MESSAGES = {
    "sensor_combined": "uint64_t timestamp;float[3] gyro_rad;uint32_t gyro_integral_dt;"
    "int32_t accelerometer_timestamp_relative;float[3] accelerometer_m_s2",
    "vehicle_magnetometer": "uint64_t timestamp;uint64_t timestamp_sample;"
    "uint32_t device_id;float[3] magnetometer_ga",
    "vehicle_attitude": "uint64_t timestamp;uint64_t timestamp_sample;float[4] q",
}


@pytest.fixture(scope="module")
def sim() -> Any:
    return simulate(duration=4.0, rate=RATE, profile="slow-rotation", sensor="mpu6050", seed=2).log


def _px4_attitude(q_enu_flu: np.ndarray) -> np.ndarray:
    """The inverse of the reader's conversion: q = conj(q_e) * q' * q_b (FRD -> NED)."""
    return qmul(qmul(qconj(Q_NED_TO_ENU), q_enu_flu), Q_FRD_TO_FLU)


def _records(sim: Any, instance: int = 0, every: int = 1) -> list[tuple[str, int, dict]]:
    out = []
    q_px4 = _px4_attitude(sim.q_ref)
    for k in range(0, sim.n, every):
        t = T0_US + k * STEP_US
        out.append(
            (
                "sensor_combined",
                instance,
                {
                    "timestamp": t,
                    "gyro_rad": frd_to_flu(sim.gyr[k]),
                    "accelerometer_m_s2": frd_to_flu(sim.acc[k]),
                },
            )
        )
        if instance == 0 and k % 4 == 1:
            mag_ga = frd_to_flu(sim.mag[k]) / 100.0
            out.append(
                (
                    "vehicle_magnetometer",
                    0,
                    {"timestamp": t + 50, "timestamp_sample": t, "magnetometer_ga": mag_ga},
                )
            )
        if instance == 0 and k % 2 == 0:
            out.append(
                ("vehicle_attitude", 0, {"timestamp": t + 80, "timestamp_sample": t, "q": q_px4[k]})
            )
    return out


@pytest.fixture
def written(sim: Any, tmp_path: Path) -> Path:
    return write_ulog(tmp_path / "flight.ulg", MESSAGES, _records(sim))


def _f32(x: np.ndarray) -> np.ndarray:
    return x.astype(np.float32).astype(np.float64)


def test_written_log_round_trip(sim: Any, written: Path) -> None:
    assert detect(written.read_bytes()[:64], written.name) is ul.ULOG
    streams = ul.read_streams(written)
    log = load(written)
    assert log.n == sim.n
    assert_array_equal(streams.imu_t_us, T0_US + np.arange(sim.n) * STEP_US)
    assert_array_equal(log.t, np.arange(sim.n) * STEP_US * 1e-6)
    # float32 in the file; FRD written, FLU read: the oracle is the float32 value, converted back.
    assert_array_equal(log.gyr, frd_to_flu(_f32(frd_to_flu(sim.gyr))))
    assert_array_equal(log.acc, frd_to_flu(_f32(frd_to_flu(sim.acc))))
    assert_allclose(log.gyr, sim.gyr, rtol=1e-6, atol=1e-7)
    # Magnetometer: its own update instants, gauss -> uT, held at the IMU stamps.
    k_mag = np.arange(1, sim.n, 4)
    assert streams.mag is not None and streams.mag.name == "vehicle_magnetometer[0]"
    assert_array_equal(streams.mag.t_us, T0_US + k_mag * STEP_US)
    assert_allclose(streams.mag.values, sim.mag[k_mag], rtol=1e-6)
    idx = np.maximum((np.arange(sim.n) - 1) // 4, 0)
    assert_allclose(log.mag, sim.mag[k_mag[idx]], rtol=1e-6)
    # the update instants come from the stamps: sample 0 holds the first, then every 4th
    assert_array_equal(log.updates["mag"], np.concatenate(([0], k_mag[1:])))
    assert_allclose(log.own_samples("mag")[0], sim.mag[k_mag], rtol=1e-6)
    assert log.meta["frame"] == "ned"  # the source's earth frame, converted to ENU
    assert any("sample and hold" in w for w in log.warnings)
    assert log.units == {"t": "us", "acc": "m/s^2", "gyr": "rad/s", "mag": "gauss"}
    # Reference: NED/FRD in the file, ENU/FLU in the log, interpolated between 100 Hz samples.
    assert log.q_ref is not None
    ref = log.q_ref[:-1]
    truth = sim.q_ref[:-1]
    dot = np.abs(np.sum(ref * truth, axis=1))
    assert np.degrees(2 * np.arccos(np.clip(dot, -1, 1))).max() < 0.01
    assert np.all(np.isnan(log.q_ref[-1]))  # after the last attitude sample


def test_instances_and_stream_names(sim: Any, tmp_path: Path) -> None:
    records = _records(sim) + _records(sim, instance=1, every=2)
    path = write_ulog(tmp_path / "two.ulg", MESSAGES, records)
    assert load(path).n == sim.n  # the instance with the most messages
    other = load(path, topics=["sensor_combined[1]"])
    assert other.n == (sim.n + 1) // 2 and other.mapping["imu_topic"] == "sensor_combined[1]"
    assert load(path, topics=["sensor_combined"]).n == sim.n  # no [i] means instance 0
    with pytest.raises(InputError, match=r"no stream 'sensor_gyro'.*sensor_combined\[1\]"):
        load(path, topics=["sensor_gyro"])
    listed = {s.name: s for s in ul.streams(path, LoadOptions())}
    assert listed["sensor_combined[0]"].count == sim.n and listed["sensor_combined[0]"].chosen
    assert not listed["sensor_combined[1]"].chosen
    assert listed["sensor_combined[0]"].rate_hz == pytest.approx(RATE)
    assert listed["vehicle_magnetometer[0]"].kind == "mag"
    assert listed["vehicle_magnetometer[0]"].rate_hz == pytest.approx(RATE / 4)
    assert listed["vehicle_attitude[0]"].kind == "attitude"


def test_cut_mid_message(written: Path, tmp_path: Path) -> None:
    data = written.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) - 7])
    with pytest.raises(InputError, match=r"cut\.ulg: the log is cut mid-message at byte \d+"):
        load(cut)


def test_damage_pyulog_prints_is_a_warning_not_output(
    written: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """A data record of an id without a subscription (a damaged log): pyulog skips it and
    prints a warning to stdout; the reader keeps stdout clean (a --json output stays JSON) and
    says it in the log's warnings."""
    orphans = [struct.pack("<HBH", 6, ord("D"), i) + bytes(4) for i in (999, 998, 999)]
    damaged = tmp_path / "damaged.ulg"
    damaged.write_bytes(written.read_bytes() + b"".join(orphans))
    log = load(damaged)
    assert capsys.readouterr().out == ""
    assert log.n == load(written).n
    assert any(
        "the ULog is damaged (records of 2 unknown stream ids skipped)" in w for w in log.warnings
    ), log.warnings
    assert not any("damaged" in w for w in load(written).warnings)


def test_not_a_ulog_and_no_imu(sim: Any, tmp_path: Path) -> None:
    short = tmp_path / "short.ulg"
    short.write_bytes(b"ULog\x01\x12\x35\x01")
    with pytest.raises(InputError, match="too short for a ULog header"):
        ul.read_streams(short)
    only_att = [r for r in _records(sim) if r[0] == "vehicle_attitude"]
    path = write_ulog(tmp_path / "att.ulg", MESSAGES, only_att)
    with pytest.raises(InputError, match="no sensor_combined message.*vehicle_attitude"):
        load(path)


# -- the real PX4 log in the shared data ----------------------------------------------------


def _sample() -> Path:
    root = shared_data_dir()
    path = None if root is None else root / "px4" / "sample.ulg"
    if path is None or not path.is_file():
        pytest.skip("shared data px4/sample.ulg is absent")
    return path


@pytest.mark.shared
def test_px4_sample_rate_count_units_and_gravity() -> None:
    log = load(_sample())
    assert log.n == 17070  # README: 17,070 samples at 250 Hz over 68.9 s
    assert log.rate == pytest.approx(250.0, rel=1e-6)
    assert log.duration == pytest.approx(68.9, abs=0.05)
    assert log.units["acc"] == "m/s^2" and log.units["gyr"] == "rad/s"
    still = np.linalg.norm(log.gyr, axis=1) < 0.05
    assert still.mean() > 0.5
    g = np.linalg.norm(log.acc[still], axis=1)
    assert np.median(g) == pytest.approx(9.81, abs=0.15)
    assert np.median(log.acc[still, 2]) > 9.0  # FLU: gravity's reaction on +z


@pytest.mark.shared
def test_px4_sample_reference_is_enu_without_a_half_turn() -> None:
    log = load(_sample())
    assert log.q_ref is not None
    still = np.linalg.norm(log.gyr, axis=1) < 0.05
    up_body = qrotate_inv(log.q_ref[still], np.array([0.0, 0.0, 1.0]))
    acc = log.acc[still] / np.linalg.norm(log.acc[still], axis=1, keepdims=True)
    angle = np.degrees(np.arccos(np.clip(np.sum(up_body * acc, axis=1), -1.0, 1.0)))
    angle = angle[np.isfinite(angle)]
    assert np.median(angle) < 2.0 and np.percentile(angle, 95) < 5.0


@pytest.mark.shared
def test_px4_sample_streams_and_truncated_copy(tmp_path: Path) -> None:
    path = _sample()
    listed = {s.name: s for s in ul.streams(path, LoadOptions())}
    assert listed["sensor_combined[0]"].count == 17070
    assert listed["vehicle_attitude[0]"].count == 6461
    data = path.read_bytes()
    cut = tmp_path / "cut.ulg"
    cut.write_bytes(data[: len(data) // 2 + 7])
    with pytest.raises(InputError, match="cut mid-message"):
        load(cut)
