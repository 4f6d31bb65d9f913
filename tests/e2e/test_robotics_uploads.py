"""Robotics logs through the real page: a ROS 1 bag the test writes from a simulated log (IMU with
the driver's orientation, a slower magnetometer topic and a camera topic beside them), and the
real PX4 ULog of the shared data. Every panel fills: Allan, signals, attitude against the
reference, and the noise table in SI units."""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from e2e_server import artifacts_dir, offline_page
from shareddata import shared_file

sys.path.insert(0, str(Path(__file__).parents[1] / "io"))
import bagfiles  # noqa: E402

from imulab.io.formats import rosbag as rb  # noqa: E402
from imulab.sim import simulate  # noqa: E402

pytestmark = pytest.mark.e2e

READY = "document.getElementById('status').textContent === 'ready'"
FAILED = "document.getElementById('status').textContent.startsWith('error')"
PANELS = ["allan-plot", "signal-plot", "attitude-plot"]


def _filled(name: str) -> str:
    plots = " && ".join(f"(document.getElementById('{p}').data || []).length > 0" for p in PANELS)
    listed = (
        f"document.querySelector('[data-testid=\"dataset-list\"]').textContent.includes({name!r})"
    )
    return f"(({plots}) && {listed} && {READY}) || {FAILED}"


@pytest.fixture()
def page(browser, server):
    blocked: list[str] = []
    pg = offline_page(browser, server, blocked)
    pg.goto(server.url + "/")
    pg.wait_for_function(f"{READY} || {FAILED}", timeout=20000)
    yield pg
    own = [u for u in blocked if "/viser/" not in u]
    assert not own, f"the dashboard tried to reach the internet: {own[:5]}"
    pg.context.close()


def _upload_and_check(page, path: Path, shot: str) -> None:
    page.set_input_files('[data-testid="upload-input"]', str(path))
    page.wait_for_function(_filled(path.name), timeout=120000)
    assert page.text_content('[data-testid="status"]') == "ready"
    attitude = page.evaluate("document.getElementById('attitude-plot').data.map(t => t.name)")
    assert any("reference" in (n or "") for n in attitude), attitude
    table = page.text_content('[data-testid="noise-table"]') or ""
    assert "rad/s" in table and "m/s²" in table
    page.screenshot(path=str(artifacts_dir() / shot), full_page=True)


def test_ros1_bag_fills_every_panel(page, tmp_path: Path) -> None:
    log = simulate(duration=60.0, rate=100.0, profile="slow-rotation", sensor="mpu6050", seed=3).log
    rb_image = "sensor_msgs/msg/Image"
    imu = bagfiles.imu_messages(log.t, log.gyr, log.acc, log.q_ref)
    mag = bagfiles.mag_messages(log.t[::4], log.mag[::4] * 1e-6)  # 25 Hz, in tesla
    topics = [
        bagfiles.Topic("/imu/data", rb.IMU_TYPE, imu),
        bagfiles.Topic("/imu/mag", rb.MAG_TYPE, mag),
        bagfiles.Topic("/camera/image_raw", rb_image, bagfiles.image_messages(log.t[::20])),
    ]
    bag = bagfiles.write_bag(tmp_path / "robot.bag", "rosbag1", topics)
    _upload_and_check(page, bag, "dashboard-ros1-bag.png")


@pytest.mark.shared
def test_px4_ulog_fills_every_panel(page) -> None:
    _upload_and_check(page, shared_file("px4", "sample.ulg"), "dashboard-px4-ulog.png")
