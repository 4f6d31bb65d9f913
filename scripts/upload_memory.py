#!/usr/bin/env python3
"""Peak resident memory (RSS) and time of one upload: in this process stage by stage, or in a
real server over the whole request.

In-process (default): runs what ``POST /api/v1/datasets`` does with a file,
``imulab.io.loader.load`` (decompress, parse, convert) then ``Store.add_dataset`` (Parquet +
catalog). Before each stage the process's high-water mark is reset (``5 > /proc/self/clear_refs``,
Linux) and read back (``VmHWM`` of ``/proc/self/status``) after it, so each line is the peak of
that stage alone, measured by the kernel, not sampled.

``--server``: starts ``imulab serve`` (empty data folder, no demo) on a free loopback port,
resets the server process's high-water mark, then does what the page does: the dry-run upload
(parse and preview), the confirmation (stored), then the first plots (the Allan answer and the
raw window of every channel). It prints each step's time and the server's peak RSS over all of
them (``VmHWM`` of ``/proc/PID/status``).

``--server --restart``: stores the file with one ``POST /datasets`` and stops the server. Then,
on the same data folder (nothing decoded in memory after a start): a server whose first request
is a window of every channel over the whole log; a second server whose first request is a window
of every channel zoomed to ``ZOOM_S`` seconds in the log's middle, then the whole-log window
twice.
Before each request the server's high-water mark is reset, so each line is the peak RSS and the
latency of that request alone.

Usage::

    python scripts/upload_memory.py FILE.csv.gz [--json]
    python scripts/upload_memory.py --server FILE.csv.gz [--json]
    python scripts/upload_memory.py --server --restart FILE.csv.gz [--json]
    python scripts/upload_memory.py --quick      # simulates a 200,000-row CSV.gz first (CI)

Output: one line per stage ``load: peak RSS 812.3 MB, 3.21 s`` (with --json an object with
``stages`` [{name, rss_before_bytes, peak_rss_bytes, wall_s}], ``rows`` and ``file_bytes``).
"""

from __future__ import annotations

import argparse
import gc
import json
import os
import socket
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from imulab.io.export import write_csv
from imulab.io.loader import load
from imulab.service.store import Store
from imulab.sim import simulate

QUICK_ROWS = 200_000
ZOOM_S = 60.0
"""Seconds of the zoomed window of ``--restart``."""


def rss_kb(field: str, pid: int | str = "self") -> int:
    """A ``VmXXX:`` field of /proc/PID/status in kB (this process by default)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/{pid}/status")


def stage(name: str, fn: Callable[[], Any]) -> tuple[Any, dict[str, Any]]:
    """Run ``fn`` with the high-water mark reset first; its result and the stage's peak RSS."""
    gc.collect()
    before = rss_kb("VmRSS") * 1024
    Path("/proc/self/clear_refs").write_text("5")
    t0 = time.perf_counter()
    value = fn()
    wall = time.perf_counter() - t0
    peak = rss_kb("VmHWM") * 1024
    return value, {"name": name, "rss_before_bytes": before, "peak_rss_bytes": peak, "wall_s": wall}


def quick_file(folder: Path, rows: int) -> Path:
    """A static mpu6050 log of ``rows`` samples at 100 Hz written as CSV.gz into ``folder``."""
    log = simulate(duration=rows / 100.0, rate=100.0, profile="static", sensor="mpu6050").log
    path = folder / "quick.csv.gz"
    write_csv(path, log)
    return path


def measure(path: Path) -> dict[str, Any]:
    """Load then store ``path`` in a fresh data directory; the stages' peaks and times."""
    with tempfile.TemporaryDirectory() as data_dir:
        store = Store(Path(data_dir))
        log, first = stage("load", lambda: load(path))
        _, second = stage("store", lambda: store.add_dataset(log, path.name))
        rows = log.n
        store.close()
    return {"file_bytes": path.stat().st_size, "rows": rows, "stages": [first, second]}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def measure_server(path: Path, flow: str = "page") -> dict[str, Any]:
    """An upload of ``path`` against a fresh ``imulab serve``: per-step times and the server's
    peak RSS over the whole request sequence. ``flow`` "page": dry run, confirm, first plots
    (what the dashboard does); "direct": one ``POST /datasets`` (what a script does), then
    the first plots."""
    import httpx  # lazy: only the server mode needs it

    port = _free_port()
    base = f"http://127.0.0.1:{port}/api/v1"
    with tempfile.TemporaryDirectory() as data_dir:
        server = _start_server(port, data_dir)
        try:
            with httpx.Client(timeout=600) as client:
                _wait_healthy(client, base)
                idle = rss_kb("VmRSS", server.pid) * 1024
                Path(f"/proc/{server.pid}/clear_refs").write_text("5")
                steps = _page_upload(client, base, path, flow == "direct", server.pid)
            peak = rss_kb("VmHWM", server.pid) * 1024
        finally:
            server.terminate()
            server.wait(30)
    return {
        "file_bytes": path.stat().st_size,
        "rows": steps.pop("rows"),
        "idle_rss_bytes": idle,
        "peak_rss_bytes": peak,
        "steps": steps,
    }


def _start_server(port: int, data_dir: str) -> subprocess.Popen[bytes]:
    """``imulab serve`` on 127.0.0.1:``port`` over ``data_dir`` (no demo, warnings only)."""
    cmd = [sys.executable, "-m", "imulab", "serve", "--port", str(port), "--no-demo"]
    cmd += ["--data-dir", data_dir, "--log-level", "warning"]
    return subprocess.Popen(cmd, env=os.environ.copy())


def _wait_healthy(client: Any, base: str) -> None:
    """Wait (at most about a minute) until the server answers ``/health``."""
    import httpx  # lazy: only the server modes need it

    for _ in range(600):
        try:
            if client.get(f"{base}/health").status_code == 200:
                return
        except httpx.TransportError:
            time.sleep(0.1)


def measure_restart(path: Path) -> dict[str, Any]:
    """Store ``path`` through a fresh ``imulab serve``, restart it on the same data folder, then
    a full-range and a zoomed window of every channel: each request's seconds and the server's
    peak RSS over it alone (high-water mark reset before each)."""
    import httpx  # lazy: only the server modes need it

    port = _free_port()
    base = f"http://127.0.0.1:{port}/api/v1"
    with tempfile.TemporaryDirectory() as data_dir, httpx.Client(timeout=600) as client:
        server = _start_server(port, data_dir)
        try:
            _wait_healthy(client, base)
            with open(path, "rb") as fh:
                r = client.post(
                    f"{base}/datasets",
                    params={"filename": path.name},
                    content=fh,
                    headers={"Content-Type": "application/octet-stream"},
                )
            r.raise_for_status()
            dataset = r.json()["dataset"]
        finally:
            server.terminate()
            server.wait(30)
        middle = dataset["duration"] / 2
        everything = {"channels": ",".join(dataset["channels"])}
        zoomed = {**everything, "t0": middle - ZOOM_S / 2, "t1": middle + ZOOM_S / 2}
        url = f"{base}/datasets/{dataset['id']}/window"
        first = [("full window, first after a restart", everything)]
        second = [
            ("zoomed window, first after a restart", zoomed),
            ("full window, second request", everything),
            ("full window, third request", everything),
        ]
        steps = []
        for requests in (first, second):
            steps += _after_restart(client, port, base, data_dir, url, requests)
    return {"file_bytes": path.stat().st_size, "rows": dataset["n"], "steps": steps}


def _after_restart(
    client: Any,
    port: int,
    base: str,
    data_dir: str,
    url: str,
    requests: list[tuple[str, dict[str, Any]]],
) -> list[dict[str, Any]]:
    """Start ``imulab serve`` on ``data_dir``, send each (name, params) GET to ``url`` in turn,
    stop it; each request's step (see :func:`_request_peak`) with the server's idle RSS."""
    server = _start_server(port, data_dir)
    try:
        _wait_healthy(client, base)
        idle = rss_kb("VmRSS", server.pid) * 1024
        return [
            {"idle_rss_bytes": idle, **_request_peak(client, url, params, name, server.pid)}
            for name, params in requests
        ]
    finally:
        server.terminate()
        server.wait(30)


def _request_peak(
    client: Any, url: str, params: dict[str, Any], name: str, pid: int
) -> dict[str, Any]:
    """One GET with the server's high-water mark reset first: its seconds, the server's
    ``server_ms`` and the server's peak RSS over it."""
    Path(f"/proc/{pid}/clear_refs").write_text("5")
    t0 = time.perf_counter()
    r = client.get(url, params=params)
    wall = time.perf_counter() - t0
    r.raise_for_status()
    return {
        "name": name,
        "wall_s": wall,
        "server_ms": r.json()["server_ms"],
        "samples": r.json()["samples"],
        "peak_rss_bytes": rss_kb("VmHWM", pid) * 1024,
    }


def _page_upload(client: Any, base: str, path: Path, direct: bool, pid: int) -> dict[str, Any]:
    """Dry run and confirm (or one direct upload), then the Allan answer and the raw windows,
    as the page asks for them; seconds each, and the server's peak RSS up to stored."""
    steps: dict[str, Any] = {}
    t0 = time.perf_counter()
    params: dict[str, Any] = {"filename": path.name} if direct else {"dry_run": 1}
    with open(path, "rb") as fh:
        r = client.post(
            f"{base}/datasets",
            params={"filename": path.name, **params},
            content=fh,
            headers={"Content-Type": "application/octet-stream"},
        )
    r.raise_for_status()
    answer = r.json()
    steps["parsed_s"] = time.perf_counter() - t0
    if not direct:
        r = client.post(f"{base}/uploads/{answer['upload_id']}/confirm", json={})
        r.raise_for_status()
    dataset = r.json()["dataset"]
    steps["stored_s"] = time.perf_counter() - t0
    steps["stored_peak_rss_bytes"] = rss_kb("VmHWM", pid) * 1024
    t1 = time.perf_counter()
    client.get(f"{base}/datasets/{dataset['id']}/allan").raise_for_status()
    channels = ",".join(answer["preview"]["channels"])
    r = client.get(f"{base}/datasets/{dataset['id']}/window", params={"channels": channels})
    r.raise_for_status()
    steps["first_plots_s"] = time.perf_counter() - t1
    steps["rows"] = dataset["n"]
    return steps


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", nargs="?", type=Path, help="the log to upload (CSV, CSV.gz, ...)")
    parser.add_argument("--quick", action="store_true", help=f"simulate {QUICK_ROWS} rows first")
    parser.add_argument("--json", action="store_true")
    parser.add_argument(
        "--server", action="store_true", help="measure a real `imulab serve` over the request"
    )
    parser.add_argument(
        "--restart",
        action="store_true",
        help="with --server: store, restart the server, then a full and a zoomed window",
    )
    parser.add_argument(
        "--flow",
        choices=("page", "direct"),
        default="page",
        help="with --server: the page's dry run + confirm, or one direct POST /datasets",
    )
    args = parser.parse_args(argv)
    if args.file is None and not args.quick:
        parser.error("give a FILE or --quick")
    with tempfile.TemporaryDirectory() as folder:
        path = quick_file(Path(folder), QUICK_ROWS) if args.quick else args.file
        if args.server and args.restart:
            result = measure_restart(path)
        else:
            result = measure_server(path, args.flow) if args.server else measure(path)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['rows']} rows, {result['file_bytes'] / 1e6:.1f} MB file")
    if args.server and args.restart:
        for s in result["steps"]:
            print(
                f"{s['name']} ({s['samples']} samples): peak RSS "
                f"{s['peak_rss_bytes'] / 1e6:.1f} MB (idle {s['idle_rss_bytes'] / 1e6:.1f} MB), "
                f"{s['wall_s']:.2f} s (server {s['server_ms'] / 1000:.2f} s)"
            )
        return 0
    if args.server:
        steps = result["steps"]
        print(
            f"server ({args.flow}): idle RSS {result['idle_rss_bytes'] / 1e6:.1f} MB, peak RSS "
            f"{steps['stored_peak_rss_bytes'] / 1e6:.1f} MB up to stored, "
            f"{result['peak_rss_bytes'] / 1e6:.1f} MB over the upload and the first plots"
        )
        print(
            f"parsed {steps['parsed_s']:.2f} s, stored {steps['stored_s']:.2f} s, first plots "
            f"{steps['first_plots_s']:.2f} s after that"
        )
        return 0
    for s in result["stages"]:
        print(
            f"{s['name']}: peak RSS {s['peak_rss_bytes'] / 1e6:.1f} MB "
            f"(from {s['rss_before_bytes'] / 1e6:.1f} MB), {s['wall_s']:.2f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
