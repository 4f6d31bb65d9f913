"""ROS bags written with rosbags' writers from a simulated log, read back through the loader."""

from __future__ import annotations

import io
import sys
import zipfile
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.testing import assert_allclose, assert_array_equal
from rosbags.highlevel import AnyReader

sys.path.insert(0, str(Path(__file__).parent))
import bagfiles  # noqa: E402
from bagfiles import KINDS, T0_NS, Topic  # noqa: E402

from imulab.errors import InputError  # noqa: E402
from imulab.io.formats import LoadOptions, detect  # noqa: E402
from imulab.io.formats import rosbag as rb  # noqa: E402
from imulab.io.loader import load  # noqa: E402
from imulab.sim import simulate  # noqa: E402

RATE = 200.0
MAG_EVERY = 4  # magnetometer at 50 Hz
IMAGE_EVERY = 20  # images at 10 Hz


@pytest.fixture(scope="module")
def sim() -> Any:
    return simulate(duration=5.0, rate=RATE, profile="slow-rotation", sensor="mpu6050", seed=1).log


def _topics(sim: Any, orientation: bool = True, zero_stamps: bool = False) -> list[Topic]:
    q = sim.q_ref if orientation else None
    mag_t = sim.t[::MAG_EVERY]
    return [
        Topic(
            "/imu/data",
            rb.IMU_TYPE,
            bagfiles.imu_messages(sim.t, sim.gyr, sim.acc, q, zero_stamps=zero_stamps),
        ),
        Topic("/imu/mag", rb.MAG_TYPE, bagfiles.mag_messages(mag_t, sim.mag[::MAG_EVERY] * 1e-6)),
        Topic(
            "/camera/image_raw",
            "sensor_msgs/msg/Image",
            bagfiles.image_messages(sim.t[::IMAGE_EVERY]),
        ),
    ]


def _write(tmp_path: Path, kind: str, topics: list[Topic]) -> Path:
    return bagfiles.write_bag(tmp_path / bagfiles.bag_name(kind), kind, topics)


def _stamps(t: np.ndarray) -> np.ndarray:
    return np.array([T0_NS + round(float(x) * 1e9) for x in t], dtype=np.int64)


@pytest.mark.parametrize("kind", KINDS)
def test_round_trip_samples_stamps_and_units(
    kind: str, sim: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = _write(tmp_path, kind, _topics(sim))
    deserialized: list[str] = []
    original = AnyReader.deserialize

    def spy(self: AnyReader, raw: bytes, typ: str) -> object:
        deserialized.append(typ)
        return original(self, raw, typ)

    monkeypatch.setattr(AnyReader, "deserialize", spy)
    streams = rb.read_streams(path, LoadOptions())
    assert "sensor_msgs/msg/Image" not in deserialized  # images are never decoded
    assert len(deserialized) <= 2  # one frame_id per topic; the samples come from the fast path
    stamps = _stamps(sim.t)
    assert_array_equal(streams.imu.stamp_ns, stamps)
    assert_array_equal(streams.mag.stamp_ns, stamps[::MAG_EVERY])
    assert_array_equal(streams.imu.receive_ns, stamps + 500_000)
    assert streams.imu.frame_id == "imu_link"
    log = load(path)
    assert log.n == sim.n
    assert_array_equal(log.t, (stamps - stamps[0]) * 1e-9)
    assert_array_equal(log.gyr, sim.gyr)
    assert_array_equal(log.acc, sim.acc)
    assert_allclose(log.q_ref, sim.q_ref, rtol=0, atol=1e-15)
    # The magnetometer: tesla in the bag, uT in the log, held at the IMU stamps.
    assert_allclose(streams.mag.values["mag"], sim.mag[::MAG_EVERY] * 1e-6, rtol=0, atol=0)
    held = sim.mag[(np.arange(sim.n) // MAG_EVERY) * MAG_EVERY]
    assert_allclose(log.mag, held, rtol=1e-14)
    # its own updates are the message stamps (not guessed from repeated values), REP-103 frame
    assert_array_equal(log.updates["mag"], np.arange(0, sim.n, MAG_EVERY))
    own, own_rate = log.own_samples("mag")
    assert_allclose(own, sim.mag[::MAG_EVERY], rtol=1e-14)
    assert own_rate == pytest.approx(RATE / MAG_EVERY, rel=1e-6)
    assert log.meta["frame"] == "enu"
    assert log.units["mag"] == "T" and log.units["gyr"] == "rad/s"
    assert log.mapping["imu_topic"] == "/imu/data" and log.mapping["mag_topic"] == "/imu/mag"
    assert log.rate == pytest.approx(RATE, rel=1e-6)


@pytest.mark.parametrize("kind", KINDS)
def test_fast_decoder_matches_the_rosbags_deserializer(kind: str, sim: Any, tmp_path: Path) -> None:
    # Alternate frame ids of different lengths: the batch falls back to the deserializer; the
    # same-length batch takes the fast path; both must give the same arrays.
    msgs = bagfiles.imu_messages(sim.t[:50], sim.gyr[:50], sim.acc[:50], sim.q_ref[:50])
    for k, (_, _, fields) in enumerate(msgs):
        fields["frame_id"] = "imu" if k % 2 else "imu_link_long"
    path = _write(tmp_path, kind, [Topic("/imu", rb.IMU_TYPE, msgs)])
    with rb.bag_path(path) as opened, rb.open_bag(opened, path.name) as reader:
        raws = [raw for _, _, raw in reader.messages(connections=reader.connections)]
        slow = rb._slow_decode(reader, raws, rb.IMU_TYPE, "/imu", 0)
        assert rb._fast_decode(raws, rb.IMU_TYPE, reader.is2) is None
        same = raws[0::2]
        fast = rb._fast_decode(same, rb.IMU_TYPE, reader.is2)
    assert fast is not None
    for key in ("stamp_ns", "gyr", "acc", "q_xyzw", "q_cov0"):
        assert_array_equal(fast[key], slow[key][0::2])


@pytest.mark.parametrize("kind", KINDS)
def test_orientation_empty_driver_and_zero_stamps(kind: str, sim: Any, tmp_path: Path) -> None:
    path = _write(tmp_path, kind, _topics(sim, orientation=False, zero_stamps=True))
    log = load(path)
    assert log.q_ref is None
    assert any("receive time" in w for w in log.warnings)
    assert_array_equal(log.t, (_stamps(sim.t) - _stamps(sim.t)[0]) * 1e-9)  # receive = stamp+0.5ms


def test_topic_choice_default_override_and_unknown(sim: Any, tmp_path: Path) -> None:
    n = sim.n
    topics = [
        Topic("/imu0/data", rb.IMU_TYPE, bagfiles.imu_messages(sim.t, sim.gyr, sim.acc, None)),
        Topic(
            "/imu1/data",
            rb.IMU_TYPE,
            bagfiles.imu_messages(sim.t[: n // 2], -sim.gyr[: n // 2], sim.acc[: n // 2], None),
        ),
        Topic("/imu1/mag", rb.MAG_TYPE, bagfiles.mag_messages(sim.t[::5], sim.mag[::5] * 1e-6)),
        Topic("/cam", "sensor_msgs/msg/Image", bagfiles.image_messages(sim.t[::50])),
    ]
    path = _write(tmp_path, "rosbag1", topics)
    log = load(path)
    assert log.n == n and log.mapping["imu_topic"] == "/imu0/data"
    assert log.mag is None  # /imu1/mag belongs to the other device
    assert any("not matched" in w for w in log.warnings)
    other = load(path, topics=["/imu1/data"])
    assert other.n == n // 2 and other.mapping["mag_topic"] == "/imu1/mag"
    assert_array_equal(other.gyr, -sim.gyr[: n // 2])
    both = load(path, topics=["/imu0/data", "/imu1/mag"])
    assert both.mapping["mag_topic"] == "/imu1/mag"
    with pytest.raises(InputError, match=r"no topic '/imu2'.*/imu0/data.*/imu1/mag"):
        load(path, topics=["/imu2"])
    with pytest.raises(InputError, match="topic /cam is sensor_msgs/msg/Image"):
        load(path, topics=["/cam"])
    listed = {s.name: s for s in rb.streams(path)}
    assert set(listed) == {"/imu0/data", "/imu1/data", "/imu1/mag"}
    assert listed["/imu0/data"].count == n and listed["/imu0/data"].chosen
    assert not listed["/imu1/data"].chosen and listed["/imu1/mag"].kind == "mag"
    assert listed["/imu0/data"].rate_hz == pytest.approx(RATE, rel=1e-6)
    assert listed["/imu1/mag"].rate_hz == pytest.approx(RATE / 5, rel=1e-6)


def test_progress_and_row_limit(sim: Any, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    path = _write(tmp_path, "ros2", _topics(sim))
    monkeypatch.setattr(rb, "BATCH", 300)
    calls: list[tuple[int, int]] = []
    streams = rb.read_streams(path, LoadOptions(), progress=lambda d, t: calls.append((d, t)))
    total = sim.n + len(sim.t[::MAG_EVERY])
    assert calls[-1] == (total, total) and len(calls) > 3
    assert [d for d, _ in calls] == sorted(d for d, _ in calls)
    assert streams.log.n == sim.n  # batches join without a seam
    with pytest.raises(InputError, match="more than the limit of 100") as err:
        load(path, max_rows=100)
    assert err.value.status_code == 413


def test_zipped_ros2_folder_as_bytes(sim: Any, tmp_path: Path) -> None:
    path = _write(tmp_path, "ros2", _topics(sim))
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w") as zf:
        for f in sorted(path.iterdir()):
            zf.write(f, f"my_bag/{f.name}")
    data = buf.getvalue()
    assert detect(data[:65536], "upload.zip") is rb.ROS2
    log = load(data, filename="upload.zip")
    assert_array_equal(log.gyr, sim.gyr)
    # The folder itself, its metadata.yaml and the .db3 file alone all open.
    assert load(path).n == sim.n
    assert load(path / "metadata.yaml").n == sim.n
    assert load(next(path.glob("*.db3"))).n == sim.n


# -- bad files ----------------------------------------------------------------------------------


def test_truncated_bags(sim: Any, tmp_path: Path) -> None:
    for kind in KINDS:
        folder = tmp_path / kind
        folder.mkdir()
        path = _write(folder, kind, _topics(sim))
        target = next(path.glob("*.db3")) if path.is_dir() else path
        data = target.read_bytes()
        cut = folder / ("cut" + target.suffix)
        cut.write_bytes(data[: len(data) // 2])
        with pytest.raises(InputError, match=r"cut\.(bag|db3|mcap)") as err:
            load(cut)
        assert "\n" not in str(err.value)


def test_unindexed_bag(sim: Any, tmp_path: Path) -> None:
    path = _write(tmp_path, "rosbag1", _topics(sim))
    data = bytearray(path.read_bytes())
    at = data.index(b"index_pos=") + len(b"index_pos=")
    data[at : at + 8] = bytes(8)  # a recording stopped before the index was written
    path.write_bytes(bytes(data))
    with pytest.raises(InputError, match="not indexed.*rosbag reindex"):
        load(path)


@pytest.mark.parametrize("kind", KINDS)
def test_bag_without_imu_topic(kind: str, sim: Any, tmp_path: Path) -> None:
    topics = [
        Topic("/camera/image_raw", "sensor_msgs/msg/Image", bagfiles.image_messages(sim.t[:20]))
    ]
    path = _write(tmp_path, kind, topics)
    with pytest.raises(InputError, match=r"no sensor_msgs/msg/Imu topic.*/camera/image_raw"):
        load(path)


def test_unknown_message_definition(sim: Any, tmp_path: Path) -> None:
    from rosbags.rosbag2 import Writer

    path = tmp_path / "custom"
    with Writer(path, version=9) as writer:
        writer.add_connection(
            "/imu/data",
            "acme_msgs/msg/Imu9",
            msgdef="this is not a message definition",
            rihs01="RIHS01_" + "0" * 64,
        )
    with pytest.raises(InputError, match="message definition"):
        load(path)


def test_sniffers_claim_only_their_files() -> None:
    assert detect(b"#ROSBAG V2.0\n" + bytes(60), "x.bag") is rb.ROSBAG1
    assert detect(b"\x89MCAP0\r\n" + bytes(60), "x.mcap") is rb.MCAP
    assert detect(b"SQLite format 3\x00" + bytes(60), "x.db3") is rb.ROS2
    assert detect(b"SQLite format 3\x00" + bytes(60), "x.sqlite") is None
    assert detect(b"t,ax,ay,az\n0,1,2,3\n", "x.csv") is None
    assert detect(b"PK\x03\x04" + bytes(60), "phone.zip") is None


@pytest.mark.parametrize("kind", KINDS)
def test_mixed_layouts_fall_back_to_the_deserializer(kind: str, sim: Any, tmp_path: Path) -> None:
    # Frame ids of two lengths: no batch has one layout (the ROS 1 index path and the batch
    # decoder both refuse it), so every message goes through rosbags' deserializer.
    msgs = bagfiles.imu_messages(sim.t, sim.gyr, sim.acc, sim.q_ref)
    for k, (_, _, fields) in enumerate(msgs):
        fields["frame_id"] = "imu" if k % 3 else "imu_link_long"
    path = _write(tmp_path, kind, [Topic("/imu", rb.IMU_TYPE, msgs)])
    with rb.bag_path(path) as opened, rb.open_bag(opened, path.name) as reader:
        assert rb._ros1_indexed(reader, reader.connections, None, 0, 0) is None
    log = load(path)
    assert_array_equal(log.t, (_stamps(sim.t) - _stamps(sim.t)[0]) * 1e-9)
    assert_array_equal(log.gyr, sim.gyr)
    assert_array_equal(log.acc, sim.acc)


@pytest.mark.parametrize("kind", ["rosbag1", "mcap"])
def test_stored_upload_without_suffix_reads_by_its_filename(
    kind: str, sim: Any, tmp_path: Path
) -> None:
    path = _write(tmp_path, kind, _topics(sim))
    stored = tmp_path / "a1b2c3"  # how the server keeps an upload
    stored.write_bytes(path.read_bytes())
    log = load(stored, filename=f"flight{path.suffix}")
    assert_array_equal(log.gyr, sim.gyr)
    assert log.source == f"flight{path.suffix}"


@pytest.mark.parametrize("name", ["run.bag", "run.mcap", "flight.ulg", "run.db3"])
def test_a_binary_name_with_other_content_says_so(name: str, tmp_path: Path) -> None:
    path = tmp_path / name
    path.write_bytes(b"t,ax,ay,az\n0,1,2,3\n")
    with pytest.raises(InputError, match=rf"{name}: named like a .* file but its content"):
        load(path)
    with pytest.raises(InputError, match="named like a"):
        load(path.read_bytes(), filename=name)


@pytest.mark.parametrize("compression", ["bz2", "lz4"])
def test_compressed_ros1_chunks(compression: str, sim: Any, tmp_path: Path) -> None:
    path = bagfiles.write_bag(tmp_path / "c.bag", "rosbag1", _topics(sim), compression)
    assert b"compression=" + compression.encode() in path.read_bytes()
    log = load(path)
    assert_array_equal(log.gyr, sim.gyr)
    assert_array_equal(log.t, (_stamps(sim.t) - _stamps(sim.t)[0]) * 1e-9)
    assert log.mapping["frame_id"] == "imu_link"


@pytest.mark.parametrize("kind", KINDS)
def test_streams_list_imu_like_topics(kind: str, sim: Any, tmp_path: Path) -> None:
    path = _write(tmp_path, kind, _topics(sim))
    listed = {s.name: s for s in rb.streams(path)}
    assert set(listed) == {"/imu/data", "/imu/mag"}  # the image topic is not IMU-like
    imu, mag = listed["/imu/data"], listed["/imu/mag"]
    assert (imu.kind, imu.count, imu.chosen) == ("imu", sim.n, True)
    assert (mag.kind, mag.count, mag.chosen) == ("mag", len(sim.t[::MAG_EVERY]), True)
    assert imu.rate_hz == pytest.approx(RATE, rel=1e-6)
    assert mag.rate_hz == pytest.approx(RATE / MAG_EVERY, rel=1e-6)


def test_magnetometer_matched_by_frame_id(sim: Any, tmp_path: Path) -> None:
    n = sim.n
    topics = [
        Topic("/xsens/imu", rb.IMU_TYPE, bagfiles.imu_messages(
            sim.t, sim.gyr, sim.acc, None, frame_id="xsens_link")),
        Topic("/bosch/imu", rb.IMU_TYPE, bagfiles.imu_messages(
            sim.t[: n // 2], sim.gyr[: n // 2], sim.acc[: n // 2], None, frame_id="bosch_link")),
        Topic("/magnetic", rb.MAG_TYPE, [
            (s, r, {**f, "frame_id": "xsens_link"})
            for s, r, f in bagfiles.mag_messages(sim.t[::5], sim.mag[::5] * 1e-6)
        ]),
    ]  # fmt: skip
    path = _write(tmp_path, "mcap", topics)
    log = load(path)
    assert log.mapping["imu_topic"] == "/xsens/imu" and log.mapping["mag_topic"] == "/magnetic"
    other = load(path, topics=["/bosch/imu"])
    assert other.mag is None  # a different frame: not this device's magnetometer


def _damaged_copies(data: bytes, count: int, seed: int) -> list[bytes]:
    """``count`` damaged copies of ``data``: random bytes overwritten, a cut, a stretch removed
    or repeated (what a failing card or an interrupted copy does to a file)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(count):
        b = bytearray(data)
        op = int(rng.integers(0, 4))
        i = int(rng.integers(0, len(b)))
        if op == 0:
            for k in rng.integers(0, len(b), int(rng.integers(1, 30))):
                b[int(k)] = int(rng.integers(0, 256))
        elif op == 1:
            b = b[:i]
        elif op == 2:
            b = b[:i] + b[i + int(rng.integers(1, 5000)) :]
        else:
            j = min(len(b), i + int(rng.integers(1, 2000)))
            b = b[:j] + b[i:j] + b[j:]
        out.append(bytes(b))
    return out


@pytest.mark.parametrize(
    ("kind", "compression"), [("rosbag1", None), ("rosbag1", "lz4"), ("mcap", None)]
)
def test_a_damaged_bag_is_read_or_refused_with_its_name(
    tmp_path: Path, kind: str, compression: str | None
) -> None:
    """Damaged copies of a bag load or raise an InputError of one line, never another
    exception (rosbags' assertions, lz4's RuntimeError and a corrupted length's MemoryError or
    OverflowError escaped before)."""
    log = simulate(duration=2.0, rate=100.0, profile="slow-rotation", sensor="mpu6050", seed=1).log
    topics = [
        Topic("/imu/data", rb.IMU_TYPE, bagfiles.imu_messages(log.t, log.gyr, log.acc, log.q_ref)),
        Topic("/imu/mag", rb.MAG_TYPE, bagfiles.mag_messages(log.t, log.mag * 1e-6)),
    ]
    path = bagfiles.write_bag(tmp_path / f"seed_{kind}", kind, topics, compression=compression)
    name = "damaged.bag" if kind == "rosbag1" else "damaged.mcap"
    refused = 0
    for data in _damaged_copies(path.read_bytes(), 80, seed=3):
        try:
            load(data, filename=name)
        except InputError as exc:
            assert str(exc) and "\n" not in str(exc), exc
            refused += 1
    assert refused > 0
