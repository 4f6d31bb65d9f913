"""Server latency while the 3D view plays back: does sending viser frames stall the event loop?

A real uvicorn server on a free loopback port runs the 3D view's router (as the dashboard's app
wires it) over a simulated 10 s yaw ramp at 100 Hz, with one connected viewer that drains every
frame. The health route is timed 40 times idle, then 40 times while playback (at 2x speed)
sends about 30 frames a second to that viewer. Goal (full run): the median request while
playing is within 10 ms of the idle median and none takes 250 ms; quick runs check only that
playback ran and every request was answered within a second.
"""

from __future__ import annotations

import contextlib
import http.client
import io
import json
import math
import socket
import statistics
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager

import msgspec
import numpy as np
import uvicorn
import viser
import websockets.sync.client as ws_client
from fastapi import FastAPI
from websockets.typing import Subprotocol

from imulab.api.viser_routes import create_router
from imulab.bench import BenchRow
from imulab.service.settings import Settings

RATE = 100.0  # Hz of the simulated attitude
DURATION = 10.0  # s
REQUESTS = 40


#: The benchmark's dataset id (the one id pattern: 16 hex digits).
BENCH_ID = "be0c4be0c4be0c4b"


def _attitude(dataset_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """A yaw ramp (0 to 90 deg over 10 s) as the reference: {name: (t (n,) s, q (n, 4))}."""
    if dataset_id != BENCH_ID:
        raise KeyError(dataset_id)
    t = np.arange(0.0, DURATION, 1.0 / RATE)
    half = np.deg2rad(t / DURATION * 90.0) / 2.0
    q = np.column_stack([np.cos(half), np.zeros_like(t), np.zeros_like(t), np.sin(half)])
    return {"reference": (t, q)}


@contextmanager
def _live_server() -> Iterator[str]:
    """host:port of a uvicorn server with the 3D view's router and a health route."""
    app = FastAPI()
    app.include_router(create_router(Settings(), _attitude))  # type: ignore[arg-type]

    @app.get("/api/v1/health")
    async def health() -> dict[str, str]:
        return {"status": "ok"}

    sock = socket.socket()
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)  # no delayed-ACK waits
    sock.bind(("127.0.0.1", 0))
    server = uvicorn.Server(uvicorn.Config(app, log_level="warning", lifespan="on"))
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10.0
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        yield f"127.0.0.1:{sock.getsockname()[1]}"
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)
        sock.close()


def _request(
    conn: http.client.HTTPConnection, method: str, path: str, body: object = None
) -> tuple[int, object]:
    """(status, decoded JSON body) of one request on a kept-alive connection."""
    data = None if body is None else json.dumps(body).encode()
    conn.request(method, path, body=data, headers={"Content-Type": "application/json"})
    response = conn.getresponse()
    return response.status, json.loads(response.read() or b"null")


def _latencies(conn: http.client.HTTPConnection) -> list[float]:
    """Seconds of each of REQUESTS health requests, 20 ms apart (inf for a failed one)."""
    out = []
    for _ in range(REQUESTS):
        t0 = time.perf_counter()
        ok = _request(conn, "GET", "/api/v1/health")[0] == 200
        out.append(time.perf_counter() - t0 if ok else math.inf)
        time.sleep(0.02)
    return out


def _viewer(base: str, stop: threading.Event, frames: list[int]) -> threading.Thread:
    """A viewer connected to the 3D view that receives (and drops) every frame until ``stop``,
    counting them in ``frames[0]``."""
    camera = msgspec.msgpack.encode(
        {
            "type": "ViewerCameraMessage",
            "wxyz": (1.0, 0.0, 0.0, 0.0),
            "position": (2.2, -4.2, 2.4),
            "fov": 1.0,
            "near": 0.01,
            "far": 100.0,
            "image_height": 600,
            "image_width": 800,
            "look_at": (0.0, 0.0, 0.0),
            "up_direction": (0.0, 0.0, 1.0),
        }
    )
    ready = threading.Event()

    def run() -> None:
        url = f"ws://{base}/viser/{BENCH_ID}"
        with ws_client.connect(
            url, subprotocols=[Subprotocol(f"viser-v{viser.__version__}")]
        ) as ws:
            ws.send(camera)
            ready.set()
            while not stop.is_set():
                try:
                    ws.recv(timeout=0.1)
                    frames[0] += 1
                except TimeoutError:
                    continue

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    ready.wait(timeout=10.0)
    return thread


def run(quick: bool) -> list[BenchRow]:
    """One row: median health latency while playing vs idle (ms in the note)."""
    stop = threading.Event()
    cursor = f"/api/v1/datasets/{BENCH_ID}/cursor"
    # viser prints a banner when the view's server starts: keep it out of the table
    with contextlib.redirect_stdout(io.StringIO()), _live_server() as base:
        host, port = base.split(":")
        conn = http.client.HTTPConnection(host, int(port), timeout=10.0)
        frames = [0]
        viewer = _viewer(base, stop, frames)
        try:
            idle = _latencies(conn)
            _request(conn, "POST", cursor, {"t": 0.0, "playing": True, "speed": 2.0})
            playing = _latencies(conn)
            state = _request(conn, "GET", cursor)[1]
            assert isinstance(state, dict)
            _request(conn, "POST", cursor, {"t": 0.0, "playing": False})
        finally:
            stop.set()
            viewer.join(timeout=5.0)
            conn.close()
    med_idle, med_play = statistics.median(idle), statistics.median(playing)
    # the viewer got frames: the view streamed to a connected client while health was asked
    played = bool(state.get("playing")) and float(state.get("t", 0.0)) > 1.0 and frames[0] > 0
    return [
        BenchRow(
            name=f"health request while the 3D view plays ({REQUESTS} requests)",
            ours_s=med_play,
            anchor="idle server",
            anchor_s=med_idle,
            ratio=med_idle / med_play if med_play > 0 else math.nan,
            target="idle + 10 ms",
            ok=played and med_play < med_idle + 0.010 and max(playing) < 0.25,
            note=f"max {max(playing) * 1e3:.1f} ms playing, {max(idle) * 1e3:.1f} ms idle; "
            f"playback {'ran' if played else 'DID NOT RUN'} (t = {state.get('t')}, "
            f"{frames[0]} frames to the viewer)",
            quick_ok=played and max(playing) < 1.0,
        )
    ]
