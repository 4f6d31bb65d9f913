"""The dashboard page with an access token, in a real headless chromium: opened once as
``/?token=...``, it must work (datasets listed, no 401) while no request after that first one
carries the token in its URL (issue 15 item 14: the token landed in access logs)."""

from __future__ import annotations

import sys
from collections.abc import Iterator
from pathlib import Path
from urllib.parse import quote

import pytest
import viser

sys.path.insert(0, str(Path(__file__).parent))
import kit  # noqa: E402

from imulab.service.settings import Settings  # noqa: E402

CHROMIUM = Path("/usr/bin/chromium")
TOKEN = "page token;+/="  # characters a cookie cannot hold as they are: percent-encoded
ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking"]


@pytest.fixture()
def browser() -> Iterator[object]:
    if not CHROMIUM.exists() or sys.platform != "linux":
        pytest.skip(f"{CHROMIUM} is missing; this browser test drives Debian's chromium")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as pw:
        b = pw.chromium.launch(executable_path=str(CHROMIUM), args=ARGS)
        try:
            yield b
        finally:
            b.close()


def test_page_keeps_the_token_out_of_urls(browser: object, tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path / "data", demo=True, token=TOKEN)
    with kit.uvicorn_thread(settings) as base:
        page = browser.new_page()  # type: ignore[attr-defined]
        urls: list[str] = []
        statuses: dict[str, int] = {}
        page.on("request", lambda req: urls.append(req.url))
        page.on("response", lambda res: statuses.__setitem__(res.url, res.status))
        console: list[str] = []
        page.on("console", lambda msg: console.append(msg.text))
        page.goto(f"{base}/?token={quote(TOKEN, safe='')}")
        # a locator, not a string predicate: the page's CSP forbids eval, and it stays on here
        page.locator('[data-testid="dataset-list"]', has_text="demo").wait_for(timeout=60_000)
        # the Allan plot drawn: plotly runs under the page's Content-Security-Policy
        page.wait_for_selector('[data-testid="allan-plot"] .main-svg', timeout=60_000)
        page.wait_for_timeout(1500)  # let the first dataset's requests go out
        blocked = [m for m in console if "Content Security Policy" in m]
        assert not blocked, blocked
        assert "token" not in page.url, page.url  # removed from the address bar
        later = [u for u in urls[1:] if "token" in u]
        assert not later, later
        api = {u: s for u, s in statuses.items() if "/api/v1/" in u}
        assert len(api) >= 3, api
        refused = {u: s for u, s in api.items() if s in (401, 403)}
        assert not refused, refused
        # a reload keeps working: the token is kept for the tab, not in the URL
        page.reload()
        page.wait_for_timeout(1000)
        assert (
            page.evaluate("fetch('/api/v1/datasets', {headers: {}}).then(r => r.status)") == 200
        )  # the SameSite cookie alone
        # the 3D view's page and its websocket (no header possible) pass on the cookie too
        assert page.evaluate("fetch('/viser/demo/').then(r => r.status)") == 200
        opened = page.evaluate(
            """() => new Promise(done => {
                const ws = new WebSocket(`ws://${location.host}/viser/demo`, [PROTOCOL]);
                ws.onopen = () => { ws.close(); done("open"); };
                ws.onerror = () => done("refused");
                setTimeout(() => done("timeout"), 20000);
            })""".replace("PROTOCOL", repr(f"viser-v{viser.__version__}"))
        )
        assert opened == "open"
        page.close()
