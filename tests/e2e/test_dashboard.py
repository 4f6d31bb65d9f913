"""The dashboard in a real browser: upload, plots, tuning, download, errors, screenshots.

A real uvicorn server (tests/e2e/conftest.py) on a free loopback port with a temporary data
directory; headless Debian chromium through Playwright; every request to a non-loopback host is
aborted and recorded, so the page must work offline (plotly.js is served by the app).
Screenshots at 1280x720 go to build/artifacts/ (or $IMULAB_ARTIFACTS).
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import numpy as np
import pytest
from e2e_server import artifacts_dir, offline_page

from imulab.io.loader import load

pytestmark = pytest.mark.e2e

_spec = importlib.util.spec_from_file_location(
    "api_conftest", Path(__file__).resolve().parents[1] / "api" / "apidata.py"
)
assert _spec is not None and _spec.loader is not None
_api = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_api)

READY = "document.getElementById('status').textContent === 'ready'"
PLOTS_FILLED = (
    "['allan-plot', 'signal-plot', 'attitude-plot'].every("
    "id => (document.getElementById(id).data || []).length > 0)"
)
FAILED = "document.getElementById('status').textContent.startsWith('error')"


def _filtered(page, channel: str) -> list[float]:
    return page.evaluate(
        """(ch) => {
          const tr = document.getElementById('signal-plot').data.find(
            t => t.meta && t.meta.channel === ch && t.meta.kind === 'filtered');
          return tr ? Array.from(tr.y) : null;
        }""",
        channel,
    )


@pytest.fixture(scope="module")
def page(browser, server, tmp_path_factory):
    blocked: list[str] = []
    pg = offline_page(browser, server, blocked)
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.goto(server.url + "/")
    pg.wait_for_function(f"{READY} || {FAILED}", timeout=20000)
    csv = tmp_path_factory.mktemp("e2e-files") / "yaw_sweep.csv"
    csv.write_bytes(_api.imu_csv(n=6000))
    pg.set_input_files('[data-testid="upload-input"]', str(csv))
    pg.wait_for_function(f"{PLOTS_FILLED} && {READY} || {FAILED}", timeout=30000)
    yield pg
    assert not errors, errors
    own = [u for u in blocked if "/viser/" not in u]
    assert not own, f"the dashboard tried to reach the internet: {own[:5]}"
    pg.context.close()


def test_upload_fills_every_panel(page) -> None:
    assert page.text_content('[data-testid="status"]') == "ready"
    offered = page.get_attribute('[data-testid="upload-input"]', "accept") or ""
    assert ".parquet" in offered and ".ulg" in offered  # from the registry (GET /meta)
    assert "yaw_sweep.csv" in page.text_content('[data-testid="dataset-list"]')
    allan = page.evaluate("document.getElementById('allan-plot').data.length")
    assert allan >= 9  # 3 sensors x 3 axes, plus bands and model lines
    layout_types = page.evaluate("document.getElementById('allan-plot').layout.xaxis.type")
    assert layout_types == "log"
    table = page.text_content('[data-testid="noise-table"]')
    assert "ARW" in table and "°/√h" in table and "°/h" in table  # deg/sqrt(h), deg/h
    kinds = page.evaluate(
        "[...new Set(document.getElementById('signal-plot').data.map(t => t.meta.kind))]"
    )
    assert sorted(kinds) == ["filtered", "raw"]
    names = page.evaluate(
        "document.getElementById('signal-plot').data.map(t => t.meta.channel + ':' + t.meta.kind)"
    )
    for ch in ("acc_x", "gyr_z", "mag_y"):
        assert f"{ch}:raw" in names and f"{ch}:filtered" in names
    xaxes = page.evaluate(
        "[...new Set(document.getElementById('signal-plot').data.map(t => t.xaxis))]"
    )
    assert xaxes == ["x"]  # one shared x axis: zoom and hover stay in sync
    verdict = page.text_content('[data-testid="verdict"]')
    assert "filtering" in verdict and "deg" in verdict
    att = page.evaluate(
        "[...new Set(document.getElementById('attitude-plot').data.map(t => t.meta.kind))]"
    )
    assert sorted(att) == ["filtered", "raw", "reference"]
    assert page.locator('[data-testid="attitude-3d"]').count() == 1
    page.screenshot(path=str(artifacts_dir() / "dashboard-1280x720.png"))
    page.screenshot(path=str(artifacts_dir() / "dashboard-full.png"), full_page=True)


def test_zoom_requests_a_finer_window(page) -> None:
    before = page.evaluate("document.getElementById('signal-plot').data[0].x.length")
    page.evaluate("Plotly.relayout('signal-plot', {'xaxis.range': [20, 22]})")
    page.wait_for_function(
        "(() => { const x = document.getElementById('signal-plot').data[0].x;"
        " return x[0] >= 19.99 && x[x.length - 1] <= 22.01; })()",
        timeout=10000,
    )
    inside = page.evaluate("document.getElementById('signal-plot').data[0].x.length")
    assert inside == 201 and before > inside  # 2 s at 100 Hz: every sample now
    att_range = page.evaluate("document.getElementById('attitude-plot').layout.xaxis.range")
    assert att_range == [20, 22]
    page.evaluate("Plotly.relayout('signal-plot', {'xaxis.autorange': true})")
    page.wait_for_function(
        "document.getElementById('signal-plot').data[0].x.slice(-1)[0] > 59", timeout=10000
    )


def test_keyboard_tuning_refilters_the_trace(page) -> None:
    before = np.array(_filtered(page, "acc_x"))
    run_before = page.evaluate("window.imulab.state.run.id")
    slider = page.locator('[data-testid="cutoff-acc"]')
    slider.focus()
    for _ in range(60):  # 0.6 decades lower: a much smoother accelerometer trace
        page.keyboard.press("ArrowLeft")
    page.wait_for_function(
        f"window.imulab.state.run && window.imulab.state.run.id !== '{run_before}' && {READY}",
        timeout=30000,
    )
    after = np.array(_filtered(page, "acc_x"))
    assert after.shape == before.shape
    assert np.std(np.diff(after)) < 0.5 * np.std(np.diff(before))
    effective = page.text_content('[data-testid="effective-acc"]')
    assert "Hz" in effective and "lag" in effective
    run = page.evaluate("window.imulab.state.run")
    fc = run["params"]["acc"]["cutoff_hz"][0]
    assert fc == pytest.approx(10 ** float(slider.input_value()), rel=1e-6)
    q_text = page.input_value('[data-testid="q-acc"]')
    assert float(q_text.split(",")[0]) == pytest.approx(run["params"]["acc"]["q"][0], rel=1e-3)
    page.screenshot(path=str(artifacts_dir() / "dashboard-tuned.png"))


def test_download_csv_has_the_columns_and_round_trips(page, tmp_path: Path) -> None:
    with page.expect_download() as info:
        page.click('[data-testid="download-csv"]')
    path = tmp_path / "filtered.csv"
    info.value.save_as(path)
    lines = path.read_text().splitlines()
    assert lines[0].startswith("# imulab filtered log")
    header = next(ln for ln in lines if not ln.startswith("#")).split(",")
    for col in ("t", "acc_x", "gyr_z", "mag_z", "qw", "roll_raw_deg", "yaw_filtered_deg"):
        assert col in header
    log = load(path)
    assert log.n == 6000 and log.acc is not None and log.q_ref is not None
    assert any(ln.startswith("# parameters acc: ") for ln in lines[:12])


def test_bad_file_shows_a_clear_error_and_the_page_keeps_working(page) -> None:
    page.set_input_files(
        '[data-testid="upload-input"]',
        files=[
            {
                "name": "notes.csv",
                "mimeType": "text/csv",
                "buffer": b"name,colour\nalice,red\nbob,blue\n" * 10,
            }
        ],
    )
    page.wait_for_function(FAILED, timeout=10000)
    text = page.text_content('[data-testid="status"]')
    assert text.startswith("error: ") and "no accelerometer" in text
    page.screenshot(path=str(artifacts_dir() / "dashboard-bad-file.png"))
    page.click('[data-testid="dataset-list"] button.pick')
    page.wait_for_function(READY, timeout=20000)


def test_two_tabs_tune_independently_and_long_logs_run_as_jobs(page, browser, server, tmp_path):
    blocked: list[str] = []
    other = offline_page(browser, server, blocked)
    try:
        other.goto(server.url + "/")
        other.wait_for_function(f"{PLOTS_FILLED} && {READY}", timeout=30000)
        ds = page.evaluate("window.imulab.state.dataset.id")
        assert other.evaluate("window.imulab.state.dataset.id") == ds
        run_other = other.evaluate("window.imulab.state.run.id")
        before_other = np.array(_filtered(other, "gyr_x"))
        run_page = page.evaluate("window.imulab.state.run.id")
        page.locator('[data-testid="cutoff-gyr"]').focus()
        for _ in range(30):
            page.keyboard.press("ArrowLeft")
        page.wait_for_function(
            f"window.imulab.state.run.id !== '{run_page}' && {READY}", timeout=30000
        )
        assert other.evaluate("window.imulab.state.run.id") == run_other
        np.testing.assert_array_equal(_filtered(other, "gyr_x"), before_other)
        # a log over the job threshold (20,000 samples here) is filtered as a job (SSE)
        big = tmp_path / "long.csv"
        big.write_bytes(_api.imu_csv(n=30_000, fs=200.0, mag=False))
        other.set_input_files('[data-testid="upload-input"]', str(big))
        other.wait_for_function(
            "window.imulab.state.dataset && window.imulab.state.dataset.n === 30000"
            f" && window.imulab.state.run && {READY} || {FAILED}",
            timeout=60000,
        )
        assert other.text_content('[data-testid="status"]') == "ready"
        assert other.evaluate("window.imulab.state.run.job_id")  # it went through a job
        assert other.locator('[data-testid="cancel-job"]').is_hidden()
        assert page.evaluate("window.imulab.state.dataset.id") == ds  # the first tab stays
    finally:
        other.context.close()
    assert not [u for u in blocked if "/viser/" not in u]


def test_cursor_hook_and_keyboard_scrub(page) -> None:
    page.evaluate("window.imulab.setCursor(12.5)")
    shapes = page.evaluate("document.getElementById('signal-plot').layout.shapes")
    assert shapes[0]["x0"] == 12.5 and shapes[0]["x1"] == 12.5
    att = page.evaluate("document.getElementById('attitude-plot').layout.shapes")
    assert att[0]["x0"] == 12.5
    page.locator('[data-testid="signal-plot"]').focus()
    page.keyboard.press("Shift+ArrowRight")
    x = page.evaluate("document.getElementById('signal-plot').layout.shapes[0].x0")
    span = page.evaluate(
        "(() => { const r = window.imulab.signals.visibleRange(); return r[1] - r[0]; })()"
    )
    assert x == pytest.approx(12.5 + span / 10, rel=1e-9)
