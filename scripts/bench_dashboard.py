#!/usr/bin/env python3
"""Latency of the dashboard's HTTP API on a real uvicorn server (loopback), as the page uses it.

1. upload-to-first-plots, 190,001-row CSV (acc, gyr, mag, reference): the page's own sequence,
   POST /datasets?dry_run=1 (streamed raw body), POST /uploads/{id}/confirm, then
   GET /allan and GET /window in parallel (target < 2 s);
2. a tuning preview on the visible window (the whole 190,001-sample log, all 9 channels):
   POST /datasets/{id}/preview, server compute time ("server_ms") and wall time (target
   < 100 ms server time);
3. GET /window on a 10,000,000-sample dataset (acc + gyr, 6 channels, 2,000 points), warm:
   whole range and a zoomed range (target < 50 ms).

Each figure is the median of several repeats (the first, cold one is reported apart).

    PYTHONPATH=backend python scripts/bench_dashboard.py [--quick]
"""

from __future__ import annotations

import argparse
import concurrent.futures as cf
import io
import socket
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import httpx
import numpy as np


def _csv(n: int, fs: float = 200.0, seed: int = 0) -> bytes:
    """A yawing sensor with noise: t, acc, gyr, mag, qw..qz (SI units)."""
    rng = np.random.default_rng(seed)
    t = np.arange(n) / fs
    yaw = 0.5 * np.sin(2 * np.pi * 0.1 * t)
    rate = 0.5 * 2 * np.pi * 0.1 * np.cos(2 * np.pi * 0.1 * t)
    acc = np.array([0.0, 0.0, 9.81]) + 0.03 * rng.standard_normal((n, 3))
    gyr = 0.003 * rng.standard_normal((n, 3))
    gyr[:, 2] += rate
    c, s = np.cos(yaw), np.sin(yaw)
    mag = np.column_stack([20 * s, 20 * c, np.full(n, -40.0)]) + 0.4 * rng.standard_normal((n, 3))
    q = np.column_stack([np.cos(yaw / 2), np.zeros(n), np.zeros(n), np.sin(yaw / 2)])
    buf = io.StringIO()
    buf.write("t,acc_x,acc_y,acc_z,gyr_x,gyr_y,gyr_z,mag_x,mag_y,mag_z,qw,qx,qy,qz\n")
    np.savetxt(buf, np.column_stack([t, acc, gyr, mag, q]), delimiter=",", fmt="%.7g")
    return buf.getvalue().encode()


def _big_log(n: int):
    from imulab.core.log import ImuLog

    rng = np.random.default_rng(1)
    t = np.arange(n) / 1000.0
    acc = np.array([0.0, 0.0, 9.81]) + 0.03 * rng.standard_normal((n, 3))
    gyr = 0.003 * rng.standard_normal((n, 3)) + np.cumsum(rng.standard_normal((n, 3)), 0) * 1e-5
    return ImuLog(
        t=t,
        acc=acc,
        gyr=gyr,
        mag=None,
        q_ref=None,
        rate=1000.0,
        units={"t": "s", "acc": "m/s^2", "gyr": "rad/s"},
        source="bench-10M",
    )


class _Server:
    def __init__(self, data_dir: Path) -> None:
        import uvicorn

        from imulab.app import create_app
        from imulab.service.settings import Settings

        with socket.socket() as s:
            s.bind(("127.0.0.1", 0))
            self.port = s.getsockname()[1]
        app = create_app(Settings(data_dir=data_dir, demo=False, job_threshold_samples=10**9))
        self.server = uvicorn.Server(
            uvicorn.Config(app, host="127.0.0.1", port=self.port, log_level="warning")
        )
        self.thread = threading.Thread(target=self.server.run, daemon=True)
        self.url = f"http://127.0.0.1:{self.port}/api/v1"

    def __enter__(self) -> _Server:
        self.thread.start()
        for _ in range(300):
            try:
                httpx.get(f"{self.url}/health", timeout=1).raise_for_status()
                return self
            except httpx.HTTPError:
                time.sleep(0.05)
        raise RuntimeError("server did not start")

    def __exit__(self, *exc: object) -> None:
        self.server.should_exit = True
        self.thread.join(10)


def _browser_upload(srv: _Server, payload: bytes, tmp: Path, repeats: int) -> tuple[str, ...]:
    """Seconds from choosing the file in upload-input to the Allan and signal plots drawn."""
    from playwright.sync_api import sync_playwright

    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "e2e"))
    from e2e_server import CHROMIUM, CHROMIUM_ARGS

    csv = tmp / "bench-browser.csv"
    csv.write_bytes(payload)
    base = srv.url.removesuffix("/api/v1")
    done = (
        "(n) => document.querySelectorAll('#dataset-list li').length === n"
        " && ['allan-plot', 'signal-plot'].every(id => (document.getElementById(id).data || [])"
        ".length > 0) && window.imulab.state.dataset && window.imulab.state.dataset.n === 190001"
    )
    times, in_page = [], []
    with sync_playwright() as pw, httpx.Client(timeout=60) as http:
        browser = pw.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_ARGS)
        for _ in range(repeats):
            # as a new user meets it: an empty store and a fresh page (no earlier dataset's
            # plots, runs or 3D view still working in the background)
            for d in http.get(f"{srv.url}/datasets").json()["datasets"]:
                http.delete(f"{srv.url}/datasets/{d['id']}")
            page = browser.new_page(viewport={"width": 1280, "height": 720})
            page.goto(base + "/")
            page.wait_for_function("document.getElementById('status').textContent === 'ready'")
            page.evaluate(
                "document.getElementById('upload-input').addEventListener('change',"
                " () => { window.__t0 = performance.now(); }, {capture: true, once: true})"
            )
            t0 = time.perf_counter()
            page.set_input_files('[data-testid="upload-input"]', str(csv))
            page.wait_for_function(done, arg=1, timeout=120000, polling=10)
            times.append(time.perf_counter() - t0)
            in_page.append(page.evaluate("performance.now() - window.__t0") / 1000)
            page.wait_for_function("document.getElementById('status').textContent === 'ready'")
            page.close()
        browser.close()
    return (
        "upload-to-first-plots in chromium: file handed to the page -> Allan + signal plots"
        f" drawn (from the input's change event: {_ms(statistics.median(in_page)).strip()} ms)",
        _ms(statistics.median(times)),
        "-",
        "< 2000",
    )


def _ms(seconds: float) -> str:
    return f"{1000 * seconds:8.1f}"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer repeats")
    ap.add_argument(
        "--browser",
        action="store_true",
        help="also time upload-to-first-plots in headless Debian chromium (the page itself)",
    )
    args = ap.parse_args()
    repeats = 3 if args.quick else 7
    rows: list[tuple[str, str, str, str]] = []
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        from imulab.service.store import Store

        store = Store(data)
        big_id = store.add_dataset(_big_log(10_000_000), "bench-10M")["id"]
        store.close()
        payload = _csv(190_001)
        with _Server(data) as srv, httpx.Client(timeout=120) as http:
            # 1. upload to first plots, as the page does it
            times, parts = [], []
            for _ in range(repeats):
                t0 = time.perf_counter()
                pre = http.post(
                    f"{srv.url}/datasets",
                    params={"dry_run": 1, "filename": "bench.csv"},
                    content=payload,
                )
                pre.raise_for_status()
                t1 = time.perf_counter()
                up = pre.json()["upload_id"]
                ds = http.post(f"{srv.url}/uploads/{up}/confirm", json={}).json()["dataset"]["id"]
                t2 = time.perf_counter()
                chans = ",".join(f"{s}_{a}" for s in ("acc", "gyr", "mag") for a in "xyz")
                with cf.ThreadPoolExecutor(2) as pool:
                    fa = pool.submit(http.get, f"{srv.url}/datasets/{ds}/allan")
                    fw = pool.submit(
                        http.get,
                        f"{srv.url}/datasets/{ds}/window",
                        params={"channels": chans, "points": 1900},
                    )
                    fw.result().raise_for_status()
                    t3 = time.perf_counter()
                    fa.result().raise_for_status()
                t4 = time.perf_counter()
                times.append(t4 - t0)
                parts.append((t1 - t0, t2 - t1, t3 - t2, t4 - t2))
            rows.append(
                (
                    "upload-to-first-plots, 190,001 rows (dry run + confirm + allan || window)",
                    _ms(statistics.median(times)),
                    "-",
                    "< 2000",
                )
            )
            med = [statistics.median(p[i] for p in parts) for i in range(4)]
            rows.append(
                (
                    "  of which: dry run (stream + parse) / confirm (store) / first window / Allan:"
                    f" {' / '.join(_ms(m).strip() for m in med)} ms; all runs"
                    f" {' '.join(_ms(t).strip() for t in times)} ms",
                    "",
                    "",
                    "",
                )
            )
            # 2. preview on the visible window (the whole log at first)
            body = {
                "preset": "thesis",
                "sensors": {"acc": {"cutoff_hz": 3.0}},
                "points": 1900,
                "channels": chans.split(","),
            }
            http.post(f"{srv.url}/datasets/{ds}/preview", json=body).raise_for_status()
            wall, server = [], []
            for i in range(repeats * 2):
                body["sensors"]["acc"]["cutoff_hz"] = 1.0 + 0.3 * i
                t0 = time.perf_counter()
                r = http.post(f"{srv.url}/datasets/{ds}/preview", json=body)
                wall.append(time.perf_counter() - t0)
                r.raise_for_status()
                server.append(r.json()["server_ms"] / 1000)
            rows.append(
                (
                    "preview (tuning), 190,001 samples visible, 9 channels",
                    _ms(statistics.median(wall)),
                    _ms(statistics.median(server)),
                    "< 100",
                )
            )
            zoom = dict(body, t0=300.0, t1=330.0)
            wall, server = [], []
            for _ in range(repeats * 2):
                t0 = time.perf_counter()
                r = http.post(f"{srv.url}/datasets/{ds}/preview", json=zoom)
                wall.append(time.perf_counter() - t0)
                server.append(r.json()["server_ms"] / 1000)
            rows.append(
                (
                    "preview (tuning), zoomed to 30 s (6,000 samples)",
                    _ms(statistics.median(wall)),
                    _ms(statistics.median(server)),
                    "< 100",
                )
            )
            # 3. window on 10 M samples
            chans6 = ",".join(f"{s}_{a}" for s in ("acc", "gyr") for a in "xyz")
            for label, extra in (
                ("whole range", {}),
                ("zoomed 1,000 s", {"t0": 4000, "t1": 5000}),
                ("zoomed 10 s", {"t0": 4000, "t1": 4010}),
            ):
                params = {"channels": chans6, "points": 2000, **extra}
                t0 = time.perf_counter()
                http.get(f"{srv.url}/datasets/{big_id}/window", params=params).raise_for_status()
                cold = time.perf_counter() - t0
                wall, server = [], []
                for _ in range(repeats * 2):
                    t0 = time.perf_counter()
                    r = http.get(f"{srv.url}/datasets/{big_id}/window", params=params)
                    wall.append(time.perf_counter() - t0)
                    server.append(r.json()["server_ms"] / 1000)
                rows.append(
                    (
                        f"window, 10,000,000 samples, 6 channels x 2,000 points, {label}"
                        f" (first call {_ms(cold).strip()} ms)",
                        _ms(statistics.median(wall)),
                        _ms(statistics.median(server)),
                        "< 50",
                    )
                )
            if args.browser:  # last: it empties the store
                rows.append(_browser_upload(srv, payload, Path(tmp), repeats))
    width = max(len(r[0]) for r in rows)
    print(f"{'measurement':<{width}}  {'wall ms':>8}  {'server ms':>9}  target ms")
    for name, wall_ms, server_ms, target in rows:
        print(f"{name:<{width}}  {wall_ms:>8}  {server_ms:>9}  {target}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
