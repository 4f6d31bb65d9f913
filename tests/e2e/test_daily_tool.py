"""The dashboard as a daily tool: state that stays true, results beside their controls, access.

Each test drives the real page (tests/e2e/conftest.py: uvicorn on loopback, headless chromium)
on logs it writes itself, except the BROAD trial 07 test, which reads the shared data and skips
without it. Screenshots at 1280x720, 1920x1080 and 800x900 go to $IMULAB_ARTIFACTS.
"""

from __future__ import annotations

import importlib.util
import itertools
import re
from pathlib import Path

import pytest
from e2e_server import Server, artifacts_dir, offline_page
from shareddata import needs_shared, shared_path

pytestmark = pytest.mark.e2e

_spec = importlib.util.spec_from_file_location(
    "api_conftest", Path(__file__).resolve().parents[1] / "api" / "apidata.py"
)
assert _spec is not None and _spec.loader is not None
_api = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_api)

READY = "document.getElementById('status').textContent === 'ready'"
FAILED = "document.getElementById('status').textContent.startsWith('error')"
FILLED = (
    "['allan-plot', 'signal-plot', 'attitude-plot'].every("
    "id => (document.getElementById(id).data || []).length > 0)"
)
BROAD07 = "07_undisturbed_fast_rotation_B.csv.gz"


def _upload(page, path: Path) -> str:
    """Upload ``path`` through the page's input; returns the new dataset's id.

    Waits for a dataset that was not in the list before (a second upload of a file with the same
    name is a new dataset: the one already open must not satisfy the wait), opened with its run
    and plots, or for this file's own upload error."""
    known = page.evaluate("(window.imulab.state.datasets || []).map(d => d.id)")
    page.set_input_files('[data-testid="upload-input"]', str(path))
    page.wait_for_function(
        f"""(() => {{
          const s = window.imulab.state;
          const error = document.getElementById('upload-error').textContent;
          if (error.startsWith({(path.name + ": ")!r})) return true;
          return !!(s.dataset && !{known!r}.includes(s.dataset.id)
            && s.dataset.name === {path.name!r} && s.run && {FILLED} && {READY});
        }})()""",
        timeout=90000,
    )
    assert page.text_content('[data-testid="upload-error"]') == ""
    assert page.text_content('[data-testid="status"]') == "ready"
    return str(page.evaluate("window.imulab.state.dataset.id"))


def _x_range(page, plot: str) -> list[float]:
    """The x range plotly shows on ``plot`` (its full layout, after autorange)."""
    return list(page.evaluate(f"document.getElementById('{plot}')._fullLayout.xaxis.range"))


def _wait_range(page, plot: str, lo: float, hi: float) -> None:
    """Wait until ``plot`` shows the x range [lo, hi] s."""
    page.wait_for_function(
        f"(() => {{ const r = document.getElementById('{plot}')._fullLayout.xaxis.range;"
        f" return Math.abs(r[0] - {lo}) < 1e-6 && Math.abs(r[1] - {hi}) < 1e-6; }})()",
        timeout=10000,
    )


def _select(page, dataset_id: str) -> None:
    page.click(f'[data-testid="dataset-list"] button.pick[data-id="{dataset_id}"]')
    page.wait_for_function(
        f"window.imulab.state.dataset.id === '{dataset_id}' && window.imulab.state.run"
        f" && window.imulab.state.run.dataset_id === '{dataset_id}' && {READY}",
        timeout=30000,
    )


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, Path]:
    folder = tmp_path_factory.mktemp("daily-files")
    files = {
        "long": ("sweep_60s.csv", _api.imu_csv(n=6000)),
        "short": ("sweep_20s.csv", _api.imu_csv(n=2000, seed=3)),
        "job": ("sweep_job.csv", _api.imu_csv(n=30_000, fs=200.0, mag=False)),
    }
    out = {}
    for key, (name, data) in files.items():
        out[key] = folder / name
        out[key].write_bytes(data)
    return out


@pytest.fixture(scope="module")
def page(browser, server, logs):
    blocked: list[str] = []
    pg = offline_page(browser, server, blocked)
    errors: list[str] = []
    pg.on("pageerror", lambda exc: errors.append(f"{exc} {exc.stack}"))
    pg.goto(server.url + "/")
    pg.wait_for_function(f"{READY} || {FAILED}", timeout=20000)
    ids = {key: _upload(pg, logs[key]) for key in ("long", "short")}
    pg.ids = ids  # type: ignore[attr-defined]
    yield pg
    assert not errors, errors
    pg.context.close()


def test_zoom_then_switch_dataset_opens_the_new_full_range(page) -> None:
    ids = page.ids
    _select(page, ids["long"])
    page.evaluate("Plotly.relayout('signal-plot', {'xaxis.range': [5, 7]})")
    page.wait_for_function("window.imulab.page.view.range !== null", timeout=5000)
    assert "t0=5" in page.url and "t1=7" in page.url
    _wait_range(page, "attitude-plot", 5, 7)
    _select(page, ids["short"])
    page.wait_for_function(
        "document.getElementById('signal-plot').data[0].x.slice(-1)[0] > 19", timeout=10000
    )
    for plot in ("signal-plot", "attitude-plot"):
        lo, hi = _x_range(page, plot)
        assert lo <= 0.01 and 19.9 <= hi < 21, (plot, lo, hi)  # the 20 s log, all of it
    assert "t0=" not in page.url and f"ds={ids['short']}" in page.url
    # the back button returns to the first dataset at its zoom
    page.go_back()
    page.wait_for_function(
        f"window.imulab.state.dataset.id === '{ids['long']}' && window.imulab.state.run && {READY}",
        timeout=30000,
    )
    _wait_range(page, "signal-plot", 5, 7)
    _wait_range(page, "attitude-plot", 5, 7)


def test_a_copied_link_reopens_dataset_run_zoom_and_cursor(page, browser, server) -> None:
    ids = page.ids
    _select(page, ids["long"])
    page.evaluate("Plotly.relayout('signal-plot', {'xaxis.range': [10, 14]})")
    page.evaluate("window.imulab.setCursor(12.25)")
    page.evaluate("window.imulab.page.set({compare: [window.imulab.state.dataset.id]})")
    page.wait_for_function("location.search.includes('t=12.25')", timeout=5000)
    link = page.url
    run = page.evaluate("window.imulab.state.run.id")
    other = offline_page(browser, server, [])
    try:
        other.goto(link)
        other.wait_for_function(f"window.imulab.state.run && {FILLED} && {READY}", timeout=30000)
        assert other.evaluate("window.imulab.state.dataset.id") == ids["long"]
        assert other.evaluate("window.imulab.state.run.id") == run
        _wait_range(other, "signal-plot", 10, 14)
        shapes = other.evaluate("document.getElementById('signal-plot').layout.shapes")
        assert shapes[0]["x0"] == pytest.approx(12.25)
        assert other.evaluate("window.imulab.page.view.compare") == [ids["long"]]
    finally:
        other.context.close()


def test_cancel_shows_the_controls_of_the_last_applied_run(page, logs) -> None:
    job_id = _upload(page, logs["job"])
    applied = page.evaluate("window.imulab.state.run")
    held: list[object] = []
    # hold the job's progress stream so the cancel button is pressed while the job runs
    page.route("**/jobs/*/events*", lambda route: held.append(route))
    page.select_option('[data-testid="preset-acc"]', "thesis")
    page.wait_for_selector('[data-testid="cancel-job"]:not([hidden])', timeout=20000)
    page.click('[data-testid="cancel-job"]')
    page.wait_for_function(
        "document.getElementById('status').textContent.includes('last applied run')",
        timeout=10000,
    )
    page.unroute("**/jobs/*/events*")
    for route in held:
        route.abort()  # type: ignore[attr-defined]
    assert page.evaluate("window.imulab.state.run.id") == applied["id"]
    for sensor, params in applied["params"].items():
        shown = page.input_value(f'[data-testid="preset-{sensor}"]')
        assert shown == params["preset"], (sensor, shown, params["preset"])
        q_text = page.input_value(f'[data-testid="q-{sensor}"]')
        if params["enabled"]:
            assert float(q_text.split(",")[0]) == pytest.approx(params["q"][0], rel=1e-3)
        else:
            assert q_text == ""
            assert page.is_disabled(f'[data-testid="q-{sensor}"]')
    assert page.locator('[data-testid="cancel-job"]').is_hidden()
    assert page.evaluate("window.imulab.state.dataset.id") == job_id


def test_result_strip_stays_in_view_while_a_cutoff_is_dragged(page) -> None:
    _select(page, page.ids["long"])
    page.evaluate("window.scrollTo(0, document.body.scrollHeight)")  # the plots scrolled away
    slider = page.locator('[data-testid="cutoff-acc"]')
    slider.scroll_into_view_if_needed()
    box = slider.bounding_box()
    assert box is not None
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + box["width"] * 0.7, y)
    page.mouse.down()
    seen = []
    for frac in (0.6, 0.5, 0.4, 0.3):
        page.mouse.move(box["x"] + box["width"] * frac, y, steps=3)
        strip = page.locator('[data-testid="result-strip"]').bounding_box()
        assert strip is not None
        seen.append(strip)
        assert strip["y"] >= 0 and strip["y"] + strip["height"] <= 720, strip
        assert strip["x"] >= 0 and strip["x"] + strip["width"] <= 1280, strip
    page.screenshot(path=str(artifacts_dir() / "daily-drag-1280x720.png"))
    run_before = page.evaluate("window.imulab.state.run.id")
    page.mouse.up()
    page.wait_for_function(
        f"window.imulab.state.run.id !== '{run_before}' && {READY}", timeout=30000
    )
    text = page.text_content('[data-testid="result-strip"]')
    assert "raw" in text and "filtered" in text and "°" in text


def test_keyboard_steps_refilter_the_whole_log_once_the_user_stops(page) -> None:
    _select(page, page.ids["long"])
    filters: list[str] = []
    previews: list[str] = []

    def count(req) -> None:
        if req.method == "POST" and req.url.endswith("/filter"):
            filters.append(req.url)
        if req.method == "POST" and req.url.endswith("/preview"):
            previews.append(req.url)

    page.on("request", count)
    run_before = page.evaluate("window.imulab.state.run.id")
    slider = page.locator('[data-testid="cutoff-gyr"]')
    slider.focus()
    for _ in range(12):
        page.keyboard.press("ArrowLeft")
    page.wait_for_function(
        f"window.imulab.state.run.id !== '{run_before}' && {READY}", timeout=30000
    )
    page.wait_for_timeout(800)
    page.remove_listener("request", count)
    assert len(filters) == 1, filters  # one whole-log run after the last step
    assert len(previews) >= 1  # the visible window followed the steps
    text = slider.get_attribute("aria-valuetext") or ""
    assert re.fullmatch(r"[\d.e+-]+ Hz", text), text
    fc = 10 ** float(slider.input_value())
    assert float(text.split()[0]) == pytest.approx(fc, rel=2e-3)


def test_invalid_q_is_marked_beside_the_field_and_cleared_when_fixed(page) -> None:
    _select(page, page.ids["long"])
    run_before = page.evaluate("window.imulab.state.run.id")
    field = page.locator('[data-testid="q-mag"]')
    if field.is_disabled():  # the search left the magnetometer unfiltered: pick a preset
        page.select_option('[data-testid="preset-mag"]', "noise-model")
        page.wait_for_function(
            f"window.imulab.state.run.id !== '{run_before}' && {READY}", timeout=30000
        )
        run_before = page.evaluate("window.imulab.state.run.id")
    for bad in ("-1", "abc"):
        field.fill(bad)
        field.press("Enter")
        assert field.get_attribute("aria-invalid") == "true"
        message = page.text_content("#err-q-mag")
        assert bad in message and "still the last run" in message
    assert page.evaluate("window.imulab.state.run.id") == run_before
    field.fill("0.001")
    assert field.get_attribute("aria-invalid") is None
    assert page.text_content("#err-q-mag") == ""


def test_upload_error_shows_in_the_upload_card_and_clears(page, logs) -> None:
    page.set_input_files(
        '[data-testid="upload-input"]',
        files=[{"name": "notes.csv", "mimeType": "text/csv", "buffer": b"a,b\n1,2\n" * 20}],
    )
    page.wait_for_function(FAILED, timeout=10000)
    text = page.text_content('[data-testid="upload-error"]')
    assert text.startswith("notes.csv: ") and "no accelerometer" in text
    assert page.locator('[data-testid="upload-error"]').is_visible()
    _upload(page, logs["short"])
    assert page.text_content('[data-testid="upload-error"]') == ""


def test_delete_asks_for_confirmation(page) -> None:
    before = page.locator('[data-testid="dataset-list"] li').count()
    target = page.ids["short"]
    button = page.locator(f'[data-testid="dataset-list"] button.delete[data-id="{target}"]')
    assert button.is_visible() and button.is_enabled()
    # Each event and its check in one page turn: the ask ends by itself after 6 s, and on a
    # loaded machine separate calls (click, wait, read, key, read) once took longer than that.
    seen = button.evaluate(
        """b => {
          const key = k => b.dispatchEvent(new KeyboardEvent('keydown', {key: k, bubbles: true}));
          const asking = () => b.classList.contains('confirming');
          b.click();
          const asked = asking(), label = b.getAttribute('aria-label');
          key('Shift');  // another key first: Escape must still cancel
          const afterShift = asking();
          key('Escape');
          const afterEscape = [asking(), b.textContent];
          b.focus(); b.click(); b.blur();  // leaving the button cancels too
          return {asked, label, afterShift, afterEscape, afterBlur: [asking(), b.textContent]};
        }"""
    )
    assert seen["asked"] and "confirm" in seen["label"]
    assert seen["afterShift"]
    assert seen["afterEscape"] == [False, "×"]
    assert seen["afterBlur"] == [False, "×"]
    page.wait_for_timeout(300)
    assert page.locator('[data-testid="dataset-list"] li').count() == before  # only asked
    # The re-ask and the confirming click in one page turn: between two separate events a loaded
    # machine let the ask be reset (a mouse click once missed the button, a polled wait once
    # saw the class gone); the handler is the same either way.
    asked = button.evaluate(
        "b => { b.click(); const asked = b.classList.contains('confirming'); b.click(); "
        "return asked; }"
    )
    assert asked  # asked again
    page.wait_for_function(
        f"document.querySelectorAll('[data-testid=\"dataset-list\"] li').length === {before - 1}",
        timeout=10000,
    )
    assert button.count() == 0  # the one asked about went, not another


def test_angle_traces_break_at_the_wrap(page) -> None:
    broken = page.evaluate(
        """async () => {
          const m = await import('/static/windowplot.js');
          return m.breakWraps([0, 1, 2, 3], [170, 179, -179, -170], 180);
        }"""
    )
    assert broken == {"x": [0, 1, None, 2, 3], "y": [170, 179, None, -179, -170]}
    steps = page.evaluate(
        """document.getElementById('attitude-plot').data.map(tr => {
          let worst = 0;
          for (let i = 1; i < tr.y.length; i++) {
            if (tr.y[i] !== null && tr.y[i - 1] !== null)
              worst = Math.max(worst, Math.abs(tr.y[i] - tr.y[i - 1]));
          }
          return worst;
        })"""
    )
    assert steps and max(steps) <= 180


def test_raw_and_filtered_differ_by_colour_and_dash(page) -> None:
    styles = page.evaluate(
        """['signal-plot', 'attitude-plot'].map(id => document.getElementById(id).data.map(
          t => [id, t.meta.kind, t.line.color, t.line.dash || 'solid', t.opacity]))"""
    )
    att = {kind: (color, dash) for plot, kind, color, dash, _ in styles[1] if plot}
    assert att["raw"][0] != att["filtered"][0] and att["raw"][1] != att["filtered"][1]
    for _plot, kind, _color, dash, opacity in itertools.chain(*styles):
        assert opacity >= 0.9, kind  # no trace told apart by transparency alone
        if kind == "raw":
            assert dash != "solid"


def test_visible_range_csv_keeps_absolute_time_and_clean_decimals(page, tmp_path) -> None:
    _select(page, page.ids["long"])
    page.evaluate("Plotly.relayout('signal-plot', {'xaxis.range': [11, 12]})")
    page.wait_for_function(
        "document.getElementById('download-range').href.includes('t0=11')", timeout=5000
    )
    with page.expect_download() as info:
        page.click('[data-testid="download-csv-range"]')
    path = tmp_path / "range.csv"
    info.value.save_as(path)
    rows = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
    times = [row.split(",")[0] for row in rows[1:]]
    assert float(times[0]) == pytest.approx(11.0, abs=0.011)
    assert float(times[-1]) == pytest.approx(12.0, abs=0.011)
    assert all(len(t.split(".")[-1]) <= 9 for t in times), times[:5]  # no 11.060000000000002


def test_controls_have_names_with_sensor_and_unit(page) -> None:
    names = page.evaluate(
        """[...document.querySelectorAll('#tuning-panel input, #tuning-panel select')].map(
          el => [el.id, el.getAttribute('aria-label') || (el.labels[0] || {}).textContent])"""
    )
    sensor_names = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}
    for element_id, name in names:
        sensor = element_id.split("-")[-1]
        if sensor in sensor_names and element_id.split("-")[0] in ("q", "r", "cutoff"):
            assert sensor_names[sensor] in name, (element_id, name)
            assert "(" in name or "Hz" in name, (element_id, name)  # a unit
    first = page.evaluate(
        """[...document.querySelectorAll('a[href], button, input, select, [tabindex]')]
          .find(el => !el.disabled && el.tabIndex >= 0).className"""
    )
    assert first == "skip-link"  # the first Tab stop skips to the signal plot
    assert page.evaluate("document.querySelector('a.skip-link').getAttribute('href')") == (
        "#signals-title"
    )
    link = page.locator("#kalibr-link")
    assert (link.get_attribute("aria-disabled") == "true") == (link.get_attribute("href") is None)


# ----------------------------------------------------------------------------- a fresh page


@pytest.fixture(scope="module")
def demo_server(tmp_path_factory):
    with Server(tmp_path_factory.mktemp("e2e-demo"), demo=True) as srv:
        yield srv


def _open_demo(browser, demo_server, size: tuple[int, int], csp: bool = False):
    pg = offline_page(browser, demo_server, [], viewport=size, csp=csp)
    return pg


def _wait_ready_without_eval(pg) -> None:
    """Wait for the page to be ready with CSS selectors only (the policy forbids eval)."""
    pg.wait_for_selector('[data-testid="status"].ready', timeout=60000)
    for plot in ("allan-plot", "signal-plot", "attitude-plot"):
        pg.wait_for_selector(f"#{plot} .scatterlayer .trace", timeout=60000)
    pg.wait_for_selector('[data-testid="status"].ready', timeout=60000)


def test_load_has_no_failed_request_and_no_console_error(browser, demo_server) -> None:
    pg = _open_demo(browser, demo_server, (1280, 720), csp=True)
    failed: list[str] = []
    console: list[str] = []
    pg.on("requestfailed", lambda r: failed.append(f"{r.url} {r.failure}"))
    pg.on("response", lambda r: failed.append(f"{r.status} {r.url}") if r.status >= 400 else None)
    pg.on("console", lambda m: console.append(m.text) if m.type == "error" else None)
    pg.on("pageerror", lambda e: console.append(str(e)))
    try:
        pg.goto(demo_server.url + "/")
        _wait_ready_without_eval(pg)
        pg.wait_for_selector('[data-testid="attitude-3d"] iframe', timeout=30000)
        pg.wait_for_timeout(1500)  # the 3D view's own requests
        # the page closes a job's event stream itself when the job ends (ERR_ABORTED)
        own = [f for f in failed if not ("/events" in f and f.endswith("net::ERR_ABORTED"))]
        assert not own, own
        assert not console, console
    finally:
        pg.context.close()


def test_first_view_tells_the_story_without_warnings(browser, demo_server) -> None:
    for size in ((1280, 720), (1920, 1080), (800, 900)):
        pg = _open_demo(browser, demo_server, size)
        try:
            pg.goto(demo_server.url + "/")
            _wait_ready_without_eval(pg)
            pg.wait_for_timeout(500)
            warnings = pg.evaluate(
                """[...document.querySelectorAll('.warn')].filter(el => {
                  const r = el.getBoundingClientRect();
                  return r.height > 0 && r.top < window.innerHeight;
                }).map(el => el.textContent)"""
            )
            assert not warnings, warnings
            if pg.evaluate("!!document.querySelector('[data-testid=\"moving-summary\"]')"):
                summary = pg.text_content('[data-testid="moving-summary"]')
                assert "static recording" in summary and "show the figures anyway" in summary
            strip = pg.text_content('[data-testid="result-strip"]')
            assert "raw" in strip and "filtered" in strip
            raw, filt = pg.evaluate(
                "['raw', 'filtered'].map(k => window.imulab.state.run.summary.errors[k]"
                ".total_rmse_deg)"
            )
            assert filt <= raw * 1.0005  # the default preset did no harm on the demo
            name = f"daily-first-view-{size[0]}x{size[1]}.png"
            pg.screenshot(path=str(artifacts_dir() / name))
            pg.screenshot(
                path=str(artifacts_dir() / name.replace(".png", "-full.png")), full_page=True
            )
        finally:
            pg.context.close()


def _boxes(pg, plot: str) -> list[dict]:
    """The text boxes of a plot: titles, legend entries, annotations (``label``) and tick labels."""
    return pg.evaluate(
        f"""(() => {{
          const pick = (sel, label) => [...document.querySelectorAll(sel)].map(el => {{
            const r = el.getBoundingClientRect();
            return {{text: el.textContent, label, x: r.x, y: r.y, w: r.width, h: r.height}};
          }});
          return [
            ...pick('#{plot} .infolayer text[class*="title"]', true),
            ...pick('#{plot} .legendtext', true),
            ...pick('#{plot} .annotation-text', true),
            ...pick('#{plot} .xtick text, #{plot} .ytick text', false),
          ].filter(b => b.w > 0 && b.h > 0);
        }})()"""
    )


def _overlap(a: dict, b: dict) -> float:
    w = min(a["x"] + a["w"], b["x"] + b["w"]) - max(a["x"], b["x"])
    h = min(a["y"] + a["h"], b["y"] + b["h"]) - max(a["y"], b["y"])
    return max(w, 0.0) * max(h, 0.0)


@pytest.mark.parametrize("size", [(800, 900), (1280, 720), (1920, 1080)])
def test_no_overlapping_text(browser, demo_server, size) -> None:
    pg = _open_demo(browser, demo_server, size)
    try:
        pg.goto(demo_server.url + "/")
        _wait_ready_without_eval(pg)
        width = pg.evaluate("document.documentElement.scrollWidth")
        assert width <= size[0], width  # no sideways scrolling
        for plot in ("allan-plot", "signal-plot", "attitude-plot"):
            boxes = _boxes(pg, plot)
            assert len(boxes) >= 3, (plot, boxes)
            seen = {(b["text"], round(b["x"]), round(b["y"])): b for b in boxes}
            clashes = [
                (a["text"], b["text"])
                for a, b in itertools.combinations(seen.values(), 2)
                if (a["label"] or b["label"]) and _overlap(a, b) > 2.0
            ]
            assert not clashes, (plot, clashes)
        name = f"daily-{size[0]}x{size[1]}-full.png"
        pg.screenshot(path=str(artifacts_dir() / name), full_page=True)
    finally:
        pg.context.close()


def test_accessibility_check_finds_nothing_serious(browser, demo_server) -> None:
    axe = pytest.importorskip("axe_playwright_python", reason="pip install axe-playwright-python")
    source = (Path(axe.__file__).parent / "axe.min.js").read_text(encoding="utf-8")
    pg = _open_demo(browser, demo_server, (1280, 720))
    try:
        pg.goto(demo_server.url + "/")
        _wait_ready_without_eval(pg)
        pg.add_script_tag(content=source)
        result = pg.evaluate(
            """async () => {
              const r = await axe.run(document, {
                runOnly: {type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa']},
                exclude: [['#attitude-3d iframe']],
              });
              return r.violations.map(v => ({id: v.id, impact: v.impact, help: v.help,
                nodes: v.nodes.slice(0, 3).map(n => n.target.join(' '))}));
            }"""
        )
        serious = [v for v in result if v["impact"] in ("serious", "critical")]
        assert not serious, serious
    finally:
        pg.context.close()


@needs_shared("broad", BROAD07)
@pytest.mark.shared
def test_broad_07_default_preset_does_not_worsen_attitude(page) -> None:
    path = shared_path("broad", BROAD07)
    assert path is not None
    _upload(page, path)
    summary = page.evaluate("window.imulab.state.run.summary")
    raw = summary["errors"]["raw"]["total_rmse_deg"]
    filtered = summary["errors"]["filtered"]["total_rmse_deg"]
    assert filtered <= raw, (raw, filtered)
    preset = page.input_value('[data-testid="preset-acc"]')
    assert preset == "best-for-attitude"
    assert page.locator('option[value="thesis"]').first.text_content().startswith("the thesis")
    note = page.text_content('[data-testid="in-sample-note"]')
    assert "BROAD" in note and "07" in note
    strip = page.text_content('[data-testid="result-strip"]')
    assert f"{raw:.3g}"[:3] in strip
    page.screenshot(path=str(artifacts_dir() / "daily-broad07-1280x720.png"))


#: Serious findings inside viser's own panel that its server API cannot reach (viser 1.1): the
#: time slider's handle and its number box carry no name of their own (the visible "Time (s)"
#: label points elsewhere), and its notification close button and panel icon button have no
#: text or aria-label. Everything else, colour contrast included, must pass.
VISER_UNFIXABLE = {"aria-input-field-name", "label", "button-name"}


def test_viser_panel_passes_axe_but_for_what_viser_cannot_set(browser, demo_server) -> None:
    axe = pytest.importorskip("axe_playwright_python", reason="pip install axe-playwright-python")
    source = (Path(axe.__file__).parent / "axe.min.js").read_text(encoding="utf-8")
    pg = _open_demo(browser, demo_server, (1280, 720))
    try:
        pg.goto(demo_server.url + "/")
        _wait_ready_without_eval(pg)
        frame = pg.wait_for_selector('[data-testid="attitude-3d"] iframe', timeout=30000)
        view = frame.content_frame()
        assert view is not None
        view.wait_for_selector('label:text-is("Time (s)")', timeout=30000)
        pg.wait_for_timeout(1000)  # the panel's elements arrive one message at a time
        view.add_script_tag(content=source)
        result = view.evaluate(
            """async () => {
              const r = await axe.run(document, {
                runOnly: {type: 'tag', values: ['wcag2a', 'wcag2aa', 'wcag21a', 'wcag21aa']},
              });
              return r.violations.map(v => ({id: v.id, impact: v.impact,
                nodes: v.nodes.slice(0, 3).map(n => n.target.join(' '))}));
            }"""
        )
        serious = [v for v in result if v["impact"] in ("serious", "critical")]
        assert not [v for v in serious if v["id"] not in VISER_UNFIXABLE], serious
        pg.screenshot(path=str(artifacts_dir() / "daily-viser-panel-1280x720.png"))
    finally:
        pg.context.close()
