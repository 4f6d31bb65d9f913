"""The 3D view inside the real dashboard (``create_app``): iframe, cursor both ways, export.

Uses the e2e conftest's ``server`` (uvicorn serving create_app on a free loopback port, empty
data directory) and ``browser`` (headless Debian chromium). The log is an ideal sensor built
here: yaw ramps from 0 deg at 2 s to 90 deg at 6 s (gyro z = 22.5 deg/s during the ramp,
accelerometer = gravity, magnetometer = the earth field seen from the body), with that
orientation as the reference. The body's quaternion is read from viser's three.js scene
(``window.__viserMutable.nodeRefFromName``, an Object3D whose ``quaternion`` is x, y, z, w) in
the dashboard's ``attitude-3d`` iframe. Every request to a non-loopback host is blocked;
screenshots go to build/artifacts/ (git-ignored).
"""

from __future__ import annotations

import io
import math
import time
from pathlib import Path
from urllib.parse import urlsplit

import httpx
import numpy as np
import pytest

from imulab.core.log import ImuLog
from imulab.core.quaternion import qmul
from imulab.io.export import write_csv
from imulab.viz import scene as sc

pytestmark = pytest.mark.e2e

REF_NODE = sc.body_node("reference")
RATE = 100.0  # Hz
DURATION = 10.0  # s
ARTIFACTS = Path(__file__).resolve().parents[2] / "build" / "artifacts"


def yaw_deg_at(t: np.ndarray | float) -> np.ndarray:
    return np.clip((np.asarray(t, dtype=np.float64) - 2.0) / 4.0, 0.0, 1.0) * 90.0


def yaw_quat(deg: np.ndarray | float) -> np.ndarray:
    half = np.deg2rad(np.atleast_1d(np.asarray(deg, dtype=np.float64))) / 2.0
    zeros = np.zeros_like(half)
    return np.column_stack((np.cos(half), zeros, zeros, np.sin(half)))


def yaw_ramp_csv() -> bytes:
    """An ideal-sensor log of the yaw ramp, as the CSV the exporter writes (SI units)."""
    t = np.arange(0.0, DURATION, 1.0 / RATE)
    yaw = np.deg2rad(yaw_deg_at(t))
    n = t.shape[0]
    gyr = np.zeros((n, 3))
    gyr[:, 2] = np.where((t > 2.0) & (t < 6.0), np.deg2rad(90.0) / 4.0, 0.0)
    acc = np.tile([0.0, 0.0, 9.81], (n, 1))
    m_enu = np.array([0.0, 22.0, -42.0])  # uT: north and down, like mid-latitudes
    # body = R(yaw)^T ENU
    mag = np.column_stack(
        (
            np.cos(yaw) * m_enu[0] + np.sin(yaw) * m_enu[1],
            -np.sin(yaw) * m_enu[0] + np.cos(yaw) * m_enu[1],
            np.full(n, m_enu[2]),
        )
    )
    log = ImuLog(t=t, acc=acc, gyr=gyr, mag=mag, q_ref=yaw_quat(np.rad2deg(yaw)), rate=RATE)
    buffer = io.BytesIO()
    write_csv(buffer, log, comments=("ideal sensor, yaw ramp 0 -> 90 deg from 2 s to 6 s",))
    return buffer.getvalue()


READ_QUAT = """(name) => {
  const m = window.__viserMutable;
  const o = m && m.nodeRefFromName[name];
  if (!o) return null;
  const q = o.quaternion;
  return [q.w, q.x, q.y, q.z];
}"""


def angle_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    d = qmul(np.asarray(q1, dtype=np.float64), np.asarray(q2) * [1, -1, -1, -1])
    return 2.0 * math.degrees(math.atan2(float(np.linalg.norm(d[1:])), abs(float(d[0]))))


def wait_for_quat(frame: object, expected: np.ndarray, timeout: float = 15.0) -> float:
    deadline = time.monotonic() + timeout
    err = math.inf
    while time.monotonic() < deadline:
        q = frame.evaluate(READ_QUAT, REF_NODE)  # type: ignore[attr-defined]
        if q is not None:
            err = angle_deg(np.array(q), expected)
            if err < 1.0:
                return err
        time.sleep(0.1)
    return err


@pytest.fixture(scope="module")
def dataset_id(server: object) -> str:
    """The yaw-ramp log, uploaded through the dashboard's API."""
    upload = httpx.post(
        f"{server.url}/api/v1/datasets",  # type: ignore[attr-defined]
        files={"file": ("yaw_ramp.csv", yaw_ramp_csv(), "text/csv")},
        timeout=60.0,
    )
    assert upload.status_code in (200, 201), upload.text
    return str(upload.json()["dataset"]["id"])


def offline_context(
    browser: object, blocked: list[str], width: int = 1280, height: int = 900, **options: object
) -> object:
    """A browser context whose requests to any non-loopback host are aborted (and recorded)."""
    viewport = {"width": width, "height": height}
    context = browser.new_context(viewport=viewport, **options)  # type: ignore[attr-defined]

    def guard(route: object) -> None:
        url = route.request.url  # type: ignore[attr-defined]
        parts = urlsplit(url)
        if parts.scheme not in ("http", "https", "ws", "wss") or parts.hostname in (
            "127.0.0.1",
            "localhost",
        ):
            route.continue_()  # type: ignore[attr-defined]
        else:
            blocked.append(url)
            route.abort()  # type: ignore[attr-defined]

    context.route("**/*", guard)
    return context


def wait_for_scene(frame: object, timeout_ms: int = 40000) -> None:
    """Wait until viser's client has the body node and has rendered a few frames."""
    frame.wait_for_function(  # type: ignore[attr-defined]
        "(n) => { const m = window.__viserMutable, tp = window.__viserTestpoints;"
        " return !!(m && m.nodeRefFromName[n] && tp && tp.rendererInfo.render.frame > 2); }",
        arg=REF_NODE,
        timeout=timeout_ms,
    )


def dismiss_software_webgl_notice(frame: object) -> None:
    notice = frame.get_by_text("Software WebGL rendering detected")  # type: ignore[attr-defined]
    if notice.count():
        frame.locator(".mantine-Notification-closeButton").first.click()  # type: ignore[attr-defined]
        notice.wait_for(state="hidden", timeout=3000)


def test_dashboard_3d_view_follows_and_moves_the_cursor(
    server: object, browser: object, dataset_id: str
) -> None:
    base = server.url  # type: ignore[attr-defined]
    blocked: list[str] = []
    context = offline_context(browser, blocked)
    page = context.new_page()  # type: ignore[attr-defined]
    try:
        page.goto(f"{base}/")
        iframe = page.locator(f'[data-testid="attitude-3d"] iframe[src^="/viser/{dataset_id}/"]')
        iframe.wait_for(state="attached", timeout=30000)
        iframe.scroll_into_view_if_needed()  # the dashboard loads it lazily
        width = iframe.evaluate("(el) => el.getBoundingClientRect().width")
        assert width >= 576, f"iframe {width}px wide: viser would switch to its mobile layout"
        frame = iframe.element_handle().content_frame()
        assert frame is not None
        wait_for_scene(frame)

        # plots -> 3D view: the cursor endpoint the plots call
        for t_cursor, yaw in ((7.0, 90.0), (4.0, 45.0)):
            moved = httpx.post(
                f"{base}/api/v1/datasets/{dataset_id}/cursor", json={"t": t_cursor}, timeout=10
            )
            assert moved.status_code == 200
            err = wait_for_quat(frame, yaw_quat(yaw)[0])
            assert err < 1.0, f"t={t_cursor}: body {err:.3f} deg from yaw {yaw}"

        # 3D view -> plots: viser's slider reaches the dashboard's plot cursor over SSE
        page.evaluate(
            """() => { const s = window.imulab.signals; window.__cursorSeen = [];
                const orig = s.setCursor.bind(s);
                s.setCursor = (t) => { window.__cursorSeen.push(t); return orig(t); }; }"""
        )
        thumb = frame.locator("[role=slider]").first
        thumb.focus()
        thumb.press("Home")
        page.wait_for_function("() => window.__cursorSeen.includes(0)", timeout=20000)
        assert wait_for_quat(frame, yaw_quat(0.0)[0]) < 1.0

        dismiss_software_webgl_notice(frame)
        httpx.post(f"{base}/api/v1/datasets/{dataset_id}/cursor", json={"t": 7.0}, timeout=10)
        assert wait_for_quat(frame, yaw_quat(90.0)[0]) < 1.0
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.locator('[data-testid="attitude-3d"]').screenshot(
            path=str(ARTIFACTS / "viser-dashboard-panel.png")
        )
        assert blocked == []
    finally:
        context.close()  # type: ignore[attr-defined]


def test_exported_html_plays_offline(
    server: object, browser: object, dataset_id: str, tmp_path: Path
) -> None:
    base = server.url  # type: ignore[attr-defined]
    response = httpx.get(
        f"{base}/api/v1/datasets/{dataset_id}/attitude3d.html", params={"fps": 20}, timeout=60
    )
    assert response.status_code == 200
    assert "attachment" in response.headers["content-disposition"]
    export = tmp_path / "attitude3d.html"
    export.write_text(response.text, encoding="utf-8")

    blocked: list[str] = []
    context = offline_context(browser, blocked, width=900, height=600, offline=True)
    page = context.new_page()  # type: ignore[attr-defined]
    try:
        page.goto(export.as_uri())
        wait_for_scene(page)
        board = page.evaluate(
            "(n) => !!window.__viserMutable.nodeRefFromName[n + '/board']", REF_NODE
        )
        assert board, "the exported scene has no sensor board"
        # the playback runs by itself in real time: the body turns, a pure yaw in 0..90 deg
        page.wait_for_function(
            "(n) => Math.abs(window.__viserMutable.nodeRefFromName[n].quaternion.z) > 0.1",
            arg=REF_NODE,
            timeout=20000,
        )
        q = np.array(page.evaluate(READ_QUAT, REF_NODE))
        assert abs(q[1]) < 1e-6 and abs(q[2]) < 1e-6
        yaw = math.degrees(2.0 * math.atan2(q[3], q[0]))
        assert 5.0 < yaw <= 90.0 + 1e-6
        dismiss_software_webgl_notice(page)
        ARTIFACTS.mkdir(parents=True, exist_ok=True)
        page.screenshot(path=str(ARTIFACTS / "viser-export-offline.png"))
        assert blocked == []
    finally:
        context.close()  # type: ignore[attr-defined]
