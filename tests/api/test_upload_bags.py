"""Uploading a ROS bag, a PX4 ULog and a Parquet table through the HTTP API: stored with the
right samples."""

from __future__ import annotations

import sys
from dataclasses import replace
from pathlib import Path

import pytest
from apidata import random_walk_csv, upload
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).parents[1] / "io"))
import bagfiles  # noqa: E402
from ulogfiles import write_ulog  # noqa: E402

from imulab.core.frames import frd_to_flu  # noqa: E402
from imulab.io.loader import load  # noqa: E402
from imulab.service.allan import allan_summary  # noqa: E402
from imulab.sim import simulate  # noqa: E402


@pytest.mark.parametrize("kind", ["rosbag1", "mcap"])
def test_upload_a_bag(kind: str, client: TestClient, tmp_path: Path) -> None:
    sim = simulate(duration=3.0, rate=100.0, profile="slow-rotation", seed=3).log
    topics = [
        bagfiles.Topic(
            "/imu/data",
            "sensor_msgs/msg/Imu",
            bagfiles.imu_messages(sim.t, sim.gyr, sim.acc, sim.q_ref),
        ),
        bagfiles.Topic("/cam", "sensor_msgs/msg/Image", bagfiles.image_messages(sim.t[::10])),
    ]
    path = bagfiles.write_bag(tmp_path / bagfiles.bag_name(kind), kind, topics)
    meta = upload(client, path.read_bytes(), f"robot{path.suffix}")["dataset"]
    assert meta["n"] == sim.n and meta["rate"] == pytest.approx(100.0, rel=1e-9)
    assert meta["has_reference"]


def test_upload_a_ulog_and_a_cut_one(client: TestClient, tmp_path: Path) -> None:
    spec = {
        "sensor_combined": "uint64_t timestamp;float[3] gyro_rad;float[3] accelerometer_m_s2",
    }
    sim = simulate(duration=3.0, rate=200.0, profile="static", seed=3).log
    records = [
        (
            "sensor_combined",
            0,
            {
                "timestamp": 10_000 + k * 5000,
                "gyro_rad": frd_to_flu(sim.gyr[k]),
                "accelerometer_m_s2": frd_to_flu(sim.acc[k]),
            },
        )
        for k in range(sim.n)
    ]
    data = write_ulog(tmp_path / "f.ulg", spec, records).read_bytes()
    meta = upload(client, data, "flight.ulg")["dataset"]
    assert meta["n"] == sim.n and meta["rate"] == pytest.approx(200.0, rel=1e-6)
    r = client.post("/api/v1/datasets", files={"file": ("cut.ulg", data[:-5], "x")})
    assert r.status_code == 400 and "cut mid-message" in r.json()["detail"]


def test_the_web_kalibr_file_names_the_bags_imu_topic() -> None:
    # the service passes the log's rostopic (set by the bag reader) as `imulab allan` does
    log = load(random_walk_csv(), filename="rw.csv")
    plain = allan_summary(log)["kalibr_yaml"]
    assert plain and "rostopic: /imu0" in plain.splitlines()
    bag = replace(log, mapping={**log.mapping, "rostopic": "/imu/data"})
    assert "rostopic: /imu/data" in allan_summary(bag)["kalibr_yaml"].splitlines()


def test_upload_a_parquet_table(client: TestClient, tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    sim = simulate(duration=3.0, rate=100.0, profile="static", seed=4).log
    cols = {"t": sim.t} | {f"gyr_{a}": sim.gyr[:, i] for i, a in enumerate("xyz")}
    cols |= {f"acc_{a}": sim.acc[:, i] for i, a in enumerate("xyz")}
    pq.write_table(pa.table(cols), tmp_path / "log.parquet")
    meta = upload(client, (tmp_path / "log.parquet").read_bytes(), "log.parquet")["dataset"]
    assert meta["n"] == sim.n and meta["rate"] == pytest.approx(100.0, rel=1e-9)
    r = client.post("/api/v1/datasets", files={"file": ("bad.parquet", b"PAR1broken", "x")})
    assert r.status_code == 400 and "not a readable Parquet file" in r.json()["detail"]
