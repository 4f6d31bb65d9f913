"""Real recordings through the real page, as a new user would upload them: the x-io Fusion sample
(deg/s, g and uT headers, jittery timestamps) and a BROAD trial (285.7 Hz, reference with NaN
rows). Every panel fills, the units are converted, and the downloaded CSV round-trips through
``imulab.load``. Skipped when ../shared/data is absent (a fresh clone has no recordings).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from e2e_server import artifacts_dir, offline_page
from shareddata import MISSING

from imulab.io.loader import load
from imulab.resources import shared_data_dir

pytestmark = pytest.mark.e2e

DATA = shared_data_dir()
READY = "document.getElementById('status').textContent === 'ready'"
FAILED = "document.getElementById('status').textContent.startsWith('error')"
FILLED = (
    "{ids}.every(id => (document.getElementById(id).data || []).length > 0) && "
    "document.getElementById('status').textContent === 'ready'"
)


def _upload(page, path: Path, plots: list[str]) -> None:
    page.set_input_files('[data-testid="upload-input"]', str(path))
    page.wait_for_function(
        f"(({FILLED.format(ids=plots)}) && "
        f"document.querySelector('[data-testid=\"dataset-list\"]').textContent"
        f".includes({path.name!r})) || {FAILED}",
        timeout=90000,
    )
    status = page.text_content('[data-testid="status"]')
    assert status == "ready", status


def _download(page, tmp_path: Path) -> Path:
    with page.expect_download(timeout=90000) as info:
        page.click('[data-testid="download-csv"]')
    out = tmp_path / "download.csv"
    info.value.save_as(out)
    return out


@pytest.fixture()
def page(browser, server):
    if DATA is None:
        pytest.skip(f"{MISSING}: no real recordings (set IMULAB_SHARED_DATA)")
    blocked: list[str] = []
    pg = offline_page(browser, server, blocked)
    pg.goto(server.url + "/")
    pg.wait_for_function(f"{READY} || {FAILED}", timeout=20000)
    yield pg
    own = [u for u in blocked if "/viser/" not in u]
    assert not own, f"the dashboard tried to reach the internet: {own[:5]}"
    pg.context.close()


def test_fusion_sample_units_are_converted(page, tmp_path: Path) -> None:
    src = DATA / "fusion_sample" / "sensor_data.csv.gz"  # type: ignore[operator]
    _upload(page, src, ["allan-plot", "signal-plot"])
    table = page.text_content('[data-testid="noise-table"]')
    assert "rad/s" in table and "m/s²" in table
    page.screenshot(path=str(artifacts_dir() / "dashboard-fusion-sample.png"))
    got = load(_download(page, tmp_path))
    raw = load(src)
    assert got.n == raw.n
    # SI in the export: |acc| ~ 9.81 m/s^2 at the start (the sample begins at rest), gyro rad/s
    assert 9.0 < float(np.median(np.linalg.norm(got.acc[:200], axis=1))) < 10.6
    np.testing.assert_allclose(got.t, raw.t, rtol=0, atol=1e-9)


def test_broad_trial_fills_every_panel_with_the_reference(page, tmp_path: Path) -> None:
    src = DATA / "broad" / "02_undisturbed_slow_rotation_B.csv.gz"  # type: ignore[operator]
    if not src.exists():
        pytest.skip(f"{MISSING}: {src}")
    _upload(page, src, ["allan-plot", "signal-plot", "attitude-plot"])
    verdict = page.text_content('[data-testid="verdict"]')
    assert "deg" in verdict
    page.screenshot(path=str(artifacts_dir() / "dashboard-broad-02.png"), full_page=True)
    got = load(_download(page, tmp_path))
    assert got.n == load(src).n and got.q_ref is not None
