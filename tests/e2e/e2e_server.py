"""Helpers of the browser tests: a real uvicorn server on a free loopback port, chromium flags."""

from __future__ import annotations

import os
import socket
import threading
import time
from pathlib import Path

import httpx

CHROMIUM = Path("/usr/bin/chromium")
CHROMIUM_ARGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
ROOT = Path(__file__).resolve().parents[2]


def artifacts_dir() -> Path:
    """Where screenshots go: $IMULAB_ARTIFACTS or build/artifacts (git-ignored)."""
    path = Path(os.environ.get("IMULAB_ARTIFACTS") or ROOT / "build" / "artifacts")
    path.mkdir(parents=True, exist_ok=True)
    return path


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class Server:
    """uvicorn serving ``create_app`` in a thread; ``url`` is its loopback base URL."""

    def __init__(self, data_dir: Path, demo: bool = False) -> None:
        import uvicorn

        from imulab.app import create_app
        from imulab.service.settings import Settings

        self.port = _free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        settings = Settings(data_dir=data_dir, demo=demo, job_threshold_samples=20_000)
        config = uvicorn.Config(
            create_app(settings), host="127.0.0.1", port=self.port, log_level="warning"
        )
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, daemon=True)

    def __enter__(self) -> Server:
        self.thread.start()
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline:
            try:
                if httpx.get(f"{self.url}/api/v1/health", timeout=1).status_code == 200:
                    return self
            except httpx.HTTPError:
                pass
            time.sleep(0.1)
        raise RuntimeError("uvicorn did not start within 30 s")

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=15)


def offline_page(
    browser: object,
    server: Server,
    blocked: list[str],
    viewport: tuple[int, int] = (1280, 720),
    csp: bool = False,
) -> object:
    """A page (1280x720 unless ``viewport``) whose every non-loopback request is aborted (and
    recorded). Playwright's string predicates (wait_for_function) evaluate their text, which the
    app's Content-Security-Policy forbids, so the policy is bypassed unless ``csp`` is True (the
    load test keeps it, to see the page itself never violates it)."""
    context = browser.new_context(  # type: ignore[attr-defined]
        viewport={"width": viewport[0], "height": viewport[1]},
        accept_downloads=True,
        bypass_csp=not csp,
    )
    page = context.new_page()

    def guard(route: object) -> None:
        url = route.request.url  # type: ignore[attr-defined]
        if url.startswith(server.url + "/") or url.startswith(("data:", "blob:")):
            route.continue_()  # type: ignore[attr-defined]
        else:
            blocked.append(url)
            route.abort()  # type: ignore[attr-defined]

    page.route("**/*", guard)
    return page
