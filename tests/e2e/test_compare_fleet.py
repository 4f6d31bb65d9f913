"""Compare, datasheet lines, the report and the Fleet page, in chromium.

The server holds two logs of apidata.imu_csv (known white noise: gyro 2e-4 rad/s/sqrt(Hz) =
0.0115 deg/s/sqrt(Hz), accel 2e-3 m/s^2/sqrt(Hz) = 204 ug/sqrt(Hz)) and a generated fleet of four
static units: three of the mpu6050 preset (gyro N 0.005 deg/s/sqrt(Hz)) and one of the phone
preset (0.007): a limit of 0.006 deg/s/sqrt(Hz) puts exactly the phone out of spec. Every request
to a non-loopback host is aborted and recorded. Screenshots go to $IMULAB_ARTIFACTS.
"""

from __future__ import annotations

import importlib.util
import io
import json
from pathlib import Path

import httpx
import pyarrow.parquet as pq
import pytest
from e2e_server import artifacts_dir, offline_page

from imulab.io.export import write_csv
from imulab.service.batch import characterize, rows_table
from imulab.sim import simulate

pytestmark = pytest.mark.e2e

_spec = importlib.util.spec_from_file_location(
    "api_data", Path(__file__).resolve().parents[1] / "api" / "apidata.py"
)
assert _spec is not None and _spec.loader is not None
_api = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_api)

READY = "document.getElementById('status').textContent === 'ready'"
FLEET_UNITS = (("unit-a", "mpu6050", 1), ("unit-b", "mpu6050", 2), ("unit-c", "phone", 3))
FLEET_UNITS += (("unit-d", "mpu6050", 4),)
FLEET_SPEC = {"gyr": {"white": {"max": 0.006, "unit": "deg/s/sqrt(Hz)"}}}


def _upload(server, name: str, data: bytes) -> str:
    r = httpx.post(
        f"{server.url}/api/v1/datasets", files={"file": (name, data, "text/csv")}, timeout=60
    )
    assert r.status_code == 201, r.text
    return str(r.json()["dataset"]["id"])


def _sim_csv(preset: str, seed: int) -> bytes:
    sim = simulate(duration=120.0, rate=100.0, profile="static", sensor=preset, seed=seed)
    buf = io.BytesIO()
    write_csv(buf, sim.log)
    return buf.getvalue()


@pytest.fixture(scope="module")
def stored(server) -> dict[str, str]:
    """Dataset name -> id: the fleet, then the two compared logs (newest: opens first)."""
    ids = {name: _upload(server, f"{name}.csv", _sim_csv(p, s)) for name, p, s in FLEET_UNITS}
    for seed in (0, 1):
        ids[f"log{seed}"] = _upload(server, f"log{seed}.csv", _api.imu_csv(n=6000, seed=seed))
    return ids


@pytest.fixture()
def page(browser, server, stored):
    blocked: list[str] = []
    pg = offline_page(browser, server, blocked)
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(str(exc)))
    pg.set_viewport_size({"width": 1280, "height": 1400})
    yield pg
    assert not errors, errors
    own = [u for u in blocked if "/viser/" not in u]
    assert not own, f"the page tried to reach the internet: {own[:5]}"
    pg.context.close()


def wait_until(page, expression: str, timeout: float) -> None:
    """Wait until ``expression`` is true, as a function (a string predicate is evaluated with
    eval, which the page's Content-Security-Policy refuses)."""
    page.wait_for_function(f"() => ({expression})", timeout=timeout)


def _open_main(page, server) -> None:
    page.goto(server.url + "/")
    wait_until(
        page,
        f"{READY} && (document.getElementById('allan-plot').data || []).length > 0",
        timeout=60000,
    )


def test_compare_two_datasets(page, server, stored) -> None:
    _open_main(page, server)
    panel = page.locator('[data-testid="compare-panel"]')
    plot = panel.locator('[data-testid="compare-plot"]')
    hint = panel.locator('[data-testid="compare-empty"]')
    # nothing compared: a one-line hint, no empty plot area
    assert hint.is_visible() and not plot.is_visible()
    assert "Tick two or more datasets" in hint.text_content()
    panel.screenshot(path=str(artifacts_dir() / "compare-empty.png"))
    panel.locator(f'input[value="{stored["log0"]}"]').check()
    panel.locator('[data-testid="compare-run"]').click()  # one is not a comparison
    page.wait_for_selector('[data-testid="compare-table"] .warn', timeout=10000)
    assert hint.is_visible() and not plot.is_visible()
    panel.locator(f'input[value="{stored["log1"]}"]').check()
    page.select_option('[data-testid="compare-baseline"]', stored["log0"])
    panel.locator('[data-testid="compare-run"]').click()
    page.wait_for_selector('[data-testid="compare-terms"]', timeout=30000)
    assert plot.is_visible() and not hint.is_visible()
    assert plot.bounding_box()["height"] >= 300  # the plot keeps its full height once shown
    datasets = page.evaluate(
        """[...new Set(document.querySelector('[data-testid="compare-plot"]').data
             .filter(t => t.meta.kind === 'adev').map(t => t.meta.dataset))]"""
    )
    assert sorted(datasets) == sorted([stored["log0"], stored["log1"]])
    curves = page.evaluate(
        """document.querySelector('[data-testid="compare-plot"]').data
             .filter(t => t.meta.kind === 'adev').length"""
    )
    bands = page.evaluate(
        """document.querySelector('[data-testid="compare-plot"]').data
             .filter(t => t.meta.kind === 'band').length"""
    )
    assert curves == bands == 2 * 3 * 3  # 2 datasets x 3 sensors x 3 axes, each with its band
    assert panel.locator("table").count() == 1
    header = panel.locator("thead th").all_text_contents()
    assert "log0.csv (baseline)" in header and "log1.csv" in header
    # the ratio is log1's value over log0's, from the same /allan answers
    ratio = page.evaluate(
        """async ([a, b]) => {
          const [x, y] = await Promise.all([a, b].map(id =>
            fetch(`/api/v1/datasets/${id}/allan`).then(r => r.json())));
          const n = (s) => s.sensors.gyr.table.find(r => r.symbol === 'N').values[0];
          return n(y) / n(x);
        }""",
        [stored["log0"], stored["log1"]],
    )
    shown = panel.locator(
        'tr[data-sensor="gyr"][data-symbol="N"][data-axis="x"] small.ratio'
    ).get_attribute("data-ratio")
    assert float(shown) == pytest.approx(ratio, rel=1e-12)
    panel.screenshot(path=str(artifacts_dir() / "compare.png"))


def test_datasheet_lines_and_verdict(page, server, stored) -> None:
    _open_main(page, server)  # log1, the newest, is selected
    panel = page.locator('[data-testid="datasheet-panel"]')
    page.fill('[data-testid="ds-gyr-white"]', "0.02")
    page.select_option('[data-testid="ds-gyr-white-unit"]', "deg/s/sqrt(hz)")
    page.fill('[data-testid="ds-acc-white"]', "100")
    page.select_option('[data-testid="ds-acc-white-unit"]', "ug/sqrt(hz)")
    panel.locator('[data-testid="datasheet-check"]').click()
    wait_until(
        page,
        """(document.getElementById('allan-plot').data || [])
             .filter(t => t.meta && t.meta.kind === 'datasheet').length === 2""",
        timeout=30000,
    )
    gyr = panel.locator('tr[data-sensor="gyr"][data-term="white"] td[data-verdict]')
    acc = panel.locator('tr[data-sensor="acc"][data-term="white"] td[data-verdict]')
    assert gyr.first.get_attribute("data-verdict") == "pass"  # 0.0115 <= 0.02
    assert set(acc.evaluate_all("els => els.map(e => e.dataset.verdict)")) == {"fail"}  # 204 > 100
    assert panel.locator('[data-testid="datasheet-overall"]').text_content() == "FAIL"
    # the white noise line is N / sqrt(tau) with N = 0.02 deg/s/sqrt(Hz) in rad/s/sqrt(Hz)
    line = page.evaluate(
        """document.getElementById('allan-plot').data.find(
             t => t.meta && t.meta.kind === 'datasheet' && t.meta.sensor === 'gyr')"""
    )
    n_si = 0.02 * 3.141592653589793 / 180
    assert line["y"][0] == pytest.approx(n_si / line["x"][0] ** 0.5, rel=1e-9)
    page.locator(".allan-card").screenshot(path=str(artifacts_dir() / "datasheet-lines.png"))
    panel.screenshot(path=str(artifacts_dir() / "datasheet-verdict.png"))
    href = page.get_attribute('[data-testid="report-link"]', "href")
    assert href and "report.html" in href and "spec=" in href


def test_report_opens_offline(page, server, stored) -> None:
    _open_main(page, server)
    page.fill('[data-testid="ds-gyr-white"]', "0.02")
    page.locator('[data-testid="datasheet-check"]').click()
    page.wait_for_selector('[data-testid="datasheet-overall"]', timeout=30000)
    href = page.get_attribute('[data-testid="report-link"]', "href")
    page.goto(server.url + href)
    page.wait_for_selector("#allan svg", timeout=60000)
    assert "imulab report: log1.csv" in page.title()
    assert page.locator("table.verdicts td.pass").count() >= 2
    assert page.locator("table.noise").count() == 3
    page.screenshot(path=str(artifacts_dir() / "report.png"), full_page=False)
    pdf = artifacts_dir() / "report.pdf"
    page.pdf(path=str(pdf), format="A4")  # the print stylesheet
    assert pdf.read_bytes().startswith(b"%PDF") and pdf.stat().st_size > 10_000


def test_fleet_page_with_one_unit_out_of_spec(page, server, stored) -> None:
    page.goto(server.url + "/")
    wait_until(page, READY, timeout=60000)
    page.click('[data-testid="fleet-link"]')
    wait_until(
        page, "document.getElementById('fleet-status').textContent === 'ready'", timeout=30000
    )
    fleet_ids = {stored[name] for name, _, _ in FLEET_UNITS}
    for box in page.locator('[data-testid="fleet-datasets"] input').all():
        if box.get_attribute("value") not in fleet_ids:
            box.uncheck()
    page.fill('[data-testid="fleet-spec"]', json.dumps(FLEET_SPEC))
    page.click('[data-testid="fleet-run"]')
    wait_until(
        page,
        "document.getElementById('fleet-status').textContent === 'ready'"
        " && (document.getElementById('fleet-plot-gyr') || {}).data",
        timeout=120000,
    )
    assert page.evaluate("document.getElementById('fleet-progress').value") == 1
    white = page.evaluate(
        """document.getElementById('fleet-plot-gyr').data.find(t => t.meta.term === 'white')"""
    )
    assert len(white["y"]) == 4 * 3  # 4 units x 3 axes
    pairs = zip(white["customdata"], white["meta"]["failed"], strict=True)
    failing = {cd[1] for cd, bad in pairs if bad}
    assert failing == {"unit-c.csv"}
    assert sum(white["meta"]["failed"]) == 3
    shapes = page.evaluate("document.getElementById('fleet-plot-gyr').layout.shapes")
    limit = 0.006 * 3.141592653589793 / 180
    assert [s["y0"] for s in shapes] == [pytest.approx(limit, rel=1e-12)]
    assert "unit-c.csv" in page.text_content('[data-testid="fleet-outliers"]')
    page.screenshot(path=str(artifacts_dir() / "fleet.png"), full_page=True)
    # a click on a unit opens its Allan panel on the main page
    index = white["meta"]["failed"].index(True)
    page.evaluate(
        """(i) => { const el = document.getElementById('fleet-plot-gyr');
           const t = el.data.find(t => t.meta.term === 'white');
           el.emit('plotly_click', {points: [{customdata: t.customdata[i]}]}); }""",
        index,
    )
    page.wait_for_url(f"**/?ds={stored['unit-c']}", timeout=30000)
    wait_until(
        page,
        f"{READY} && document.querySelector('#dataset-list li.selected')"
        f" && document.querySelector('#dataset-list li.selected').dataset.id"
        f" === '{stored['unit-c']}'",
        timeout=60000,
    )


def test_fleet_page_opens_a_results_file(page, server, tmp_path) -> None:
    rows = []
    for name, preset, seed in FLEET_UNITS:
        path = tmp_path / f"{name}.csv"
        path.write_bytes(_sim_csv(preset, seed))
        rows += characterize(str(path))
    results = tmp_path / "results.parquet"
    pq.write_table(rows_table(rows), results)
    page.goto(server.url + "/static/fleet.html")
    wait_until(page, "document.getElementById('fleet-status').textContent === 'ready'", 30000)
    page.fill('[data-testid="fleet-spec"]', json.dumps(FLEET_SPEC))
    page.set_input_files('[data-testid="fleet-file"]', str(results))
    wait_until(page, "(document.getElementById('fleet-plot-gyr') || {}).data", 60000)
    white = page.evaluate(
        "document.getElementById('fleet-plot-gyr').data.find(t => t.meta.term === 'white')"
    )
    expect = [r["white"] for r in rows if r["sensor"] == "gyr"]
    assert sorted(white["y"]) == pytest.approx(sorted(expect), rel=1e-12)
    pairs = zip(white["customdata"], white["meta"]["failed"], strict=True)
    assert {cd[1].rsplit("/", 1)[-1] for cd, bad in pairs if bad} == {"unit-c.csv"}
