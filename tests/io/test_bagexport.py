"""``imulab filter FILE.bag -o OUT.bag``: the filtered IMU as <topic>/filtered in a bag copy."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from numpy.testing import assert_allclose, assert_array_equal

sys.path.insert(0, str(Path(__file__).parent))
import bagfiles  # noqa: E402
from bagfiles import KINDS, Topic  # noqa: E402

from imulab.cli import main  # noqa: E402
from imulab.core.kalman import filter_log  # noqa: E402
from imulab.errors import InputError  # noqa: E402
from imulab.io.formats import rosbag as rb  # noqa: E402
from imulab.io.formats.bagexport import is_bag_export, write_filtered_bag  # noqa: E402
from imulab.io.loader import load  # noqa: E402
from imulab.sim import simulate  # noqa: E402

OUT = {"rosbag1": "out.bag", "ros2": "out_ros2", "mcap": "out.mcap"}


@pytest.fixture(scope="module")
def sim() -> Any:
    return simulate(duration=4.0, rate=100.0, profile="slow-rotation", seed=4).log


def _bag(tmp_path: Path, kind: str, sim: Any) -> Path:
    topics = [
        Topic("/imu/data", rb.IMU_TYPE, bagfiles.imu_messages(sim.t, sim.gyr, sim.acc, sim.q_ref)),
        Topic("/imu/mag", rb.MAG_TYPE, bagfiles.mag_messages(sim.t[::4], sim.mag[::4] * 1e-6)),
        Topic("/cam", "sensor_msgs/msg/Image", bagfiles.image_messages(sim.t[::10])),
    ]
    return bagfiles.write_bag(tmp_path / bagfiles.bag_name(kind), kind, topics)


def _raw(path: Path, topic: str) -> list[tuple[int, bytes]]:
    with rb.bag_path(path) as opened, rb.open_bag(opened, path.name) as reader:
        conns = [c for c in reader.connections if c.topic == topic]
        return [(t, bytes(raw)) for _, t, raw in reader.messages(connections=conns)]


@pytest.mark.parametrize("kind", KINDS)
def test_filter_cli_writes_a_bag_of_the_same_kind(
    kind: str, sim: Any, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    src = _bag(tmp_path, kind, sim)
    out = tmp_path / OUT[kind]
    assert main(["filter", str(src), "-o", str(out), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["output"] == str(out)
    assert rb.bag_kind(out) == kind
    expected = filter_log(load(src), preset="thesis").log
    got = load(out, topics=["/imu/data/filtered"])
    assert_array_equal(got.t, expected.t)
    assert_array_equal(got.gyr, expected.gyr)
    assert_array_equal(got.acc, expected.acc)
    assert_allclose(got.q_ref, sim.q_ref, atol=1e-15)  # the header and orientation are kept
    assert not np.array_equal(got.gyr, sim.gyr)  # the filter did something
    # Everything else is copied record for record (images untouched).
    for topic in ("/imu/data", "/imu/mag", "/cam"):
        assert _raw(out, topic) == _raw(src, topic)
    assert load(out).mapping["imu_topic"] == "/imu/data"  # the original stays the default


def test_bag_export_refuses_mismatched_kinds_and_existing_output(sim: Any, tmp_path: Path) -> None:
    src = _bag(tmp_path, "rosbag1", sim)
    assert not is_bag_export(src, tmp_path / "out.csv")
    with pytest.raises(InputError, match="a mcap output needs a mcap input"):
        is_bag_export(src, tmp_path / "out.mcap")
    csv = tmp_path / "x.csv"
    csv.write_text("t,ax\n")
    with pytest.raises(InputError, match="needs a rosbag1 input"):
        is_bag_export(csv, tmp_path / "out.bag")
    log = load(src)
    with pytest.raises(InputError, match="exists already"):
        write_filtered_bag(src, src, log)
    short = filter_log(load(src), preset="none").log
    cut = type(short)(
        t=short.t[:-1], acc=short.acc[:-1], gyr=short.gyr[:-1], mag=None, q_ref=None,
        rate=short.rate, mapping=short.mapping,
    )  # fmt: skip
    with pytest.raises(InputError, match="the log has 399 samples, topic /imu/data 400"):
        write_filtered_bag(src, tmp_path / "o.bag", cut)


def test_kalibr_yaml_names_the_bag_topic(tmp_path: Path) -> None:
    # White noise plus a strong rate random walk: both Kalibr terms identifiable in 300 s.
    fs, n = 100.0, 30_000
    rng = np.random.default_rng(5)
    cols = 0.02 * np.sqrt(fs) * rng.standard_normal((n, 6))
    cols += np.cumsum(1e-2 / np.sqrt(fs) * rng.standard_normal((n, 6)), axis=0)
    t = np.arange(n) / fs
    acc = cols[:, :3] + np.array([0.0, 0.0, 9.81])
    msgs = bagfiles.imu_messages(t, cols[:, 3:], acc, None)
    path = bagfiles.write_bag(
        tmp_path / "kalibr.bag", "rosbag1", [Topic("/vi_sensor/imu0", rb.IMU_TYPE, msgs)]
    )
    out = tmp_path / "imu.yaml"
    assert main(["allan", str(path), "--kalibr", str(out), "--json"]) == 0
    doc = yaml.safe_load(out.read_text())
    assert doc["rostopic"] == "/vi_sensor/imu0"
    assert doc["update_rate"] == pytest.approx(fs)
