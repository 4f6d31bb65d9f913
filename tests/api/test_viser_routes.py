"""The 3D attitude view's routes, against a real uvicorn server on a free loopback port.

The app is a real FastAPI app that includes ``imulab.api.viser_routes.create_router`` and a
health route (the dashboard's ``create_app`` wires the same router; see the module docstring
of imulab.api.viser_routes). The attitude is a simulated log with a known yaw ramp: 0 deg until
t = 2 s, 90 deg from t = 6 s, linear in between, so every orientation has a closed form.
"""

from __future__ import annotations

import base64
import json
import math
import queue
import re
import socket
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import httpx
import msgspec
import numpy as np
import pytest
import uvicorn
import viser
import websockets.exceptions
import websockets.sync.client as ws_client
import zstandard
from fastapi import FastAPI
from numpy.testing import assert_allclose

from imulab.api.viser_routes import create_router
from imulab.core.quaternion import qmul
from imulab.errors import InputError
from imulab.service.settings import Settings
from imulab.viz import scene as sc

RATE = 100.0  # Hz
DURATION = 10.0  # s
SUBPROTOCOL = f"viser-v{viser.__version__}"
REF_NODE = sc.body_node("reference")


# -- the simulated attitude --------------------------------------------------------------------


def yaw_deg_at(t: np.ndarray | float) -> np.ndarray:
    """The known yaw (deg) of the simulated log: 0 until 2 s, ramp to 90 at 6 s, then 90."""
    return np.clip((np.asarray(t, dtype=np.float64) - 2.0) / 4.0, 0.0, 1.0) * 90.0


def quat_axis_angle(axis: tuple[float, float, float], deg: np.ndarray | float) -> np.ndarray:
    half = np.deg2rad(np.atleast_1d(np.asarray(deg, dtype=np.float64))) / 2.0
    ax = np.asarray(axis, dtype=np.float64)
    return np.column_stack((np.cos(half), np.sin(half)[:, None] * ax[None, :]))


def simulated_attitude() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """reference = the truth; raw = truth with a 5 deg roll in the body frame (pure inclination
    error); filtered = a 3 deg yaw offset in the earth frame (pure heading error)."""
    t = np.arange(0.0, DURATION, 1.0 / RATE)
    q_ref = quat_axis_angle((0, 0, 1), yaw_deg_at(t))
    q_raw = qmul(q_ref, quat_axis_angle((1, 0, 0), 5.0))
    q_filt = qmul(quat_axis_angle((0, 0, 1), 3.0), q_ref)
    return {"reference": (t, q_ref), "raw": (t, q_raw), "filtered": (t, q_filt)}


ATTITUDE = simulated_attitude()
# datasets a test may change or delete (as a new run or a DELETE would in the store)
MUTABLE: dict[str, dict[str, tuple[np.ndarray, np.ndarray]]] = {}


def get_attitude(dataset_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    if dataset_id == "5151515151515151":
        return ATTITUDE
    return MUTABLE[dataset_id]  # KeyError: unknown dataset


def angle_between_deg(q1: np.ndarray, q2: np.ndarray) -> float:
    """Rotation angle of q1 * conj(q2) in degrees (atan2 form: accurate near zero)."""
    d = qmul(np.asarray(q1, dtype=np.float64), np.asarray(q2) * [1, -1, -1, -1])
    return 2.0 * math.degrees(math.atan2(float(np.linalg.norm(d[1:])), abs(float(d[0]))))


# -- a live server -----------------------------------------------------------------------------


def make_app(settings: Settings) -> tuple[FastAPI, object]:
    app = FastAPI()
    router = create_router(settings, get_attitude)
    app.include_router(router)

    @app.get("/api/v1/health")
    async def health() -> dict[str, str]:
        return {"status": "ok"}

    return app, router.hub  # type: ignore[attr-defined]


@contextmanager
def live_server(settings: Settings) -> Iterator[tuple[str, object]]:
    app, hub = make_app(settings)
    sock = socket.socket()
    # uvicorn sets TCP_NODELAY only on sockets it creates; without it, loopback requests
    # wait ~40 ms on delayed ACKs. Accepted sockets inherit the option.
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    sock.bind(("127.0.0.1", 0))
    port = sock.getsockname()[1]
    server = uvicorn.Server(
        uvicorn.Config(app, log_level="warning", timeout_graceful_shutdown=2, lifespan="on")
    )
    thread = threading.Thread(target=server.run, kwargs={"sockets": [sock]}, daemon=True)
    thread.start()
    deadline = time.monotonic() + 10.0
    while not server.started and time.monotonic() < deadline:
        time.sleep(0.02)
    try:
        yield f"127.0.0.1:{port}", hub
    finally:
        server.should_exit = True
        thread.join(timeout=10.0)
        sock.close()


@pytest.fixture(scope="module")
def live() -> Iterator[tuple[str, object]]:
    with live_server(Settings()) as srv:
        yield srv


@pytest.fixture(scope="module")
def base(live: tuple[str, object]) -> str:
    return live[0]


@pytest.fixture()
def http(base: str) -> Iterator[httpx.Client]:
    with httpx.Client(base_url=f"http://{base}", timeout=10.0) as client:
        yield client


# -- decoding what viser sends -----------------------------------------------------------------


def decode_frame(frame: bytes) -> list[dict]:
    """viser's wire format: sizes (2 x uint64 LE), zstd msgpack, then raw binary buffers."""
    inner_len = int.from_bytes(frame[:8], "little")
    compressed_len = int.from_bytes(frame[8:16], "little")
    inner = zstandard.ZstdDecompressor().decompress(
        frame[16 : 16 + compressed_len], max_output_size=inner_len
    )
    return list(msgspec.msgpack.decode(inner)["messages"])


def receive_until(ws, predicate, timeout: float = 15.0) -> dict:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        try:
            frame = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
        except TimeoutError:
            break
        for message in decode_frame(frame):
            if predicate(message):
                return message
    raise AssertionError("viser did not send the expected message in time")


def is_orientation(name: str):
    return lambda m: m["type"] == "SetOrientationMessage" and m["name"] == name


def client_message(message_type: str, **fields: object) -> bytes:
    return msgspec.msgpack.encode({"type": message_type, **fields})


# What a browser sends first: viser registers a client (and dispatches its GUI events) only
# after its first camera message.
CAMERA = client_message(
    "ViewerCameraMessage",
    wxyz=(1.0, 0.0, 0.0, 0.0),
    position=(2.2, -4.2, 2.4),
    fov=1.0,
    near=0.01,
    far=100.0,
    image_height=600,
    image_width=800,
    look_at=(0.0, 0.0, 0.0),
    up_direction=(0.0, 0.0, 1.0),
)


# -- pure functions of the scene module --------------------------------------------------------


def test_quaternion_at_interpolates_the_yaw_ramp_in_closed_form() -> None:
    t, q = ATTITUDE["reference"]
    track = sc.make_tracks({"reference": (t, q)})[0]
    for t_query in (0.0, 3.005, 4.0, 5.2345, 6.0, 7.5, 100.0, -1.0):
        expected = quat_axis_angle((0, 0, 1), yaw_deg_at(min(max(t_query, 0.0), t[-1])))[0]
        assert angle_between_deg(sc.quaternion_at(track, t_query), expected) < 1e-6


def test_slerp_between_samples_follows_the_great_circle() -> None:
    q0 = quat_axis_angle((0, 0, 1), 0.0)[0]
    q1 = quat_axis_angle((0, 0, 1), 80.0)[0]
    for u in (0.0, 0.25, 0.5, 1.0):
        assert_allclose(sc.slerp(q0, q1, u), quat_axis_angle((0, 0, 1), 80.0 * u)[0], atol=1e-12)
    # -q1 is the same rotation: the short way round is taken
    assert_allclose(sc.slerp(q0, -q1, 0.5), quat_axis_angle((0, 0, 1), 40.0)[0], atol=1e-12)


def test_attitude_error_splits_inclination_and_heading() -> None:
    q_ref = quat_axis_angle((0, 0, 1), 37.0)[0]
    roll5 = qmul(q_ref, quat_axis_angle((1, 0, 0), 5.0)[0])
    yaw3 = qmul(quat_axis_angle((0, 0, 1), 3.0)[0], q_ref)
    # BROAD's acos formula (the RMSE table's) is exact to about 1e-6 deg on a zero component
    assert_allclose(sc.attitude_error_deg(roll5, q_ref), (5.0, 5.0, 0.0), atol=1e-5)
    assert_allclose(sc.attitude_error_deg(yaw3, q_ref), (3.0, 0.0, 3.0), atol=1e-5)
    assert all(math.isnan(v) for v in sc.attitude_error_deg(np.full(4, np.nan), q_ref))


def test_make_tracks_checks_shapes_and_fixes_signs() -> None:
    t = np.arange(5.0)
    q = quat_axis_angle((0, 0, 1), np.linspace(0.0, 40.0, 5))
    q[2] *= -2.0  # same rotation, flipped sign and not unit
    (track,) = sc.make_tracks({"raw": (t, q)})
    assert_allclose(np.linalg.norm(track.q, axis=1), 1.0, rtol=1e-12)
    assert np.all(np.einsum("ij,ij->i", track.q[1:], track.q[:-1]) > 0)
    with pytest.raises(InputError, match="'raw'.*shape"):
        sc.make_tracks({"raw": (t, q[:, :3])})
    with pytest.raises(InputError, match="strictly increasing"):
        sc.make_tracks({"raw": (t[::-1], q)})
    with pytest.raises(InputError, match="at most 3"):
        sc.make_tracks({str(i): (t, q) for i in range(4)})


# -- the page and the relay --------------------------------------------------------------------


def test_page_is_served_same_origin(http: httpx.Client) -> None:
    page = http.get("/viser/5151515151515151/")
    assert page.status_code == 200
    assert page.headers["content-type"].startswith("text/html")
    assert '<div id="root"></div>' in page.text
    assert page.text == (Path(viser.__file__).parent / "client/build/index.html").read_text()
    redirect = http.get("/viser/5151515151515151", follow_redirects=False)
    assert (
        redirect.status_code == 307 and redirect.headers["location"] == "/viser/5151515151515151/"
    )
    missing = http.get("/viser/nope/")
    assert missing.status_code == 404 and missing.json() == {"detail": "unknown dataset 'nope'"}


@pytest.mark.parametrize("path", ["/viser/5151515151515151", "/viser/5151515151515151/ws"])
def test_relay_passes_the_subprotocol_and_viser_scene(base: str, http: httpx.Client, path: str):
    http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 4.0, "playing": False})
    with ws_client.connect(f"ws://{base}{path}", subprotocols=[SUBPROTOCOL]) as ws:
        assert ws.subprotocol == SUBPROTOCOL
        expected = quat_axis_angle((0, 0, 1), 45.0)[0]
        # the replay ends with the current cursor: yaw 45 deg at t = 4 s (waited for, then
        # nothing else after it: a pause in the replay on a loaded machine is not its end)
        latest = receive_until(
            ws,
            lambda m: (
                is_orientation(REF_NODE)(m)
                and angle_between_deg(np.array(m["wxyz"]), expected) < 1e-6
            ),
        )
        try:
            while True:
                for m in decode_frame(ws.recv(timeout=0.5)):
                    if is_orientation(REF_NODE)(m):
                        latest = m
        except TimeoutError:
            pass
        assert angle_between_deg(np.array(latest["wxyz"]), expected) < 1e-6
        http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 7.0})
        moved = receive_until(ws, is_orientation(REF_NODE))
        expected = quat_axis_angle((0, 0, 1), 90.0)[0]
        assert angle_between_deg(np.array(moved["wxyz"]), expected) < 1e-6


def test_relay_without_the_subprotocol_is_rejected_by_viser(base: str) -> None:
    with ws_client.connect(f"ws://{base}/viser/5151515151515151") as ws:
        with pytest.raises(websockets.exceptions.ConnectionClosed) as closed:
            ws.recv(timeout=5)
    assert closed.value.rcvd is not None and closed.value.rcvd.code == 1002


def test_relay_refuses_cross_origin_and_unknown_datasets(base: str) -> None:
    with pytest.raises(websockets.exceptions.InvalidStatus) as cross:
        ws_client.connect(
            f"ws://{base}/viser/5151515151515151",
            subprotocols=[SUBPROTOCOL],
            origin="http://evil.example",
        )
    assert cross.value.response.status_code == 403
    with pytest.raises(websockets.exceptions.InvalidStatus) as unknown:
        ws_client.connect(f"ws://{base}/viser/nope", subprotocols=[SUBPROTOCOL])
    assert unknown.value.response.status_code == 403
    same = ws_client.connect(
        f"ws://{base}/viser/5151515151515151", subprotocols=[SUBPROTOCOL], origin=f"http://{base}"
    )
    same.close()


def test_share_url_requests_from_a_client_are_ignored(live: tuple[str, object]) -> None:
    base, hub = live
    view = hub.view("5151515151515151")  # type: ignore[attr-defined]
    with ws_client.connect(f"ws://{base}/viser/5151515151515151", subprotocols=[SUBPROTOCOL]) as ws:
        receive_until(ws, lambda m: m["type"] == "FrameMessage" and m["name"] == REF_NODE)
        ws.send(CAMERA)
        ws.send(client_message("ShareUrlRequest"))
        time.sleep(0.5)
    assert view.server._share_tunnel is None  # no tunnel to share.viser.studio was opened


def test_viser_listens_on_loopback_only(live: tuple[str, object]) -> None:
    _, hub = live
    view = hub.view("5151515151515151")  # type: ignore[attr-defined]
    port = view.port
    assert view.server.get_host() == "127.0.0.1"
    listening = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        path = Path(table)
        if not path.exists():
            continue
        for line in path.read_text().splitlines()[1:]:
            local, state = line.split()[1], line.split()[3]
            addr, port_hex = local.rsplit(":", 1)
            if state == "0A" and int(port_hex, 16) == port:  # 0A = LISTEN
                listening.append(addr)
    assert listening == ["0100007F"], listening  # 127.0.0.1 (little-endian hex), IPv4 only
    # and nothing answers on this machine's other addresses
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.connect(("10.255.255.255", 1))  # UDP connect sends nothing; picks the route
        own_ip = probe.getsockname()[0]
    except OSError:
        own_ip = "127.0.0.1"
    finally:
        probe.close()
    if not own_ip.startswith("127."):
        with pytest.raises(OSError):
            socket.create_connection((own_ip, port), timeout=1.0).close()


def test_page_load_rebuilds_the_view_when_the_tracks_changed(
    live: tuple[str, object], http: httpx.Client
) -> None:
    _, hub = live
    MUTABLE["7272727272727272"] = {"reference": ATTITUDE["reference"]}
    assert http.get("/viser/7272727272727272/").status_code == 200
    first = hub.view("7272727272727272")  # type: ignore[attr-defined]
    http.post("/api/v1/datasets/7272727272727272/cursor", json={"t": 4.0})
    assert http.get("/viser/7272727272727272/").status_code == 200
    assert hub.view("7272727272727272") is first  # same tracks: same view
    MUTABLE["7272727272727272"] = dict(ATTITUDE)  # a finished run adds the estimates
    assert http.get("/viser/7272727272727272/").status_code == 200
    second = hub.view("7272727272727272")  # type: ignore[attr-defined]
    assert second is not first and [tr.name for tr in second.tracks] == [
        "reference",
        "raw",
        "filtered",
    ]
    assert second.state().t == 4.0  # the cursor survives the rebuild
    del MUTABLE["7272727272727272"]  # the dataset is deleted
    assert http.get("/viser/7272727272727272/").status_code == 404
    assert http.get("/api/v1/datasets/7272727272727272/cursor").status_code == 404


# -- the access token --------------------------------------------------------------------------


def test_token_is_enforced_on_page_relay_cursor_and_export() -> None:
    with live_server(Settings(token="s3cret")) as (base, _hub):
        with httpx.Client(base_url=f"http://{base}", timeout=10.0) as http:
            assert http.get("/viser/5151515151515151/").status_code == 401
            assert http.get("/viser/5151515151515151/?token=wrong").status_code == 401
            page = http.get("/viser/5151515151515151/?token=s3cret")
            assert page.status_code == 200
            cookie = page.headers["set-cookie"]
            assert "imulab_token=s3cret" in cookie and "Path=/viser/5151515151515151" in cookie
            assert "HttpOnly" in cookie and "SameSite=strict" in cookie
            assert (
                http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 1.0}).status_code
                == 401
            )
            bearer = {"Authorization": "Bearer s3cret"}
            ok = http.post(
                "/api/v1/datasets/5151515151515151/cursor", json={"t": 1.0}, headers=bearer
            )
            assert ok.status_code == 200
            assert http.get("/api/v1/datasets/5151515151515151/attitude3d.html").status_code == 401
            assert http.get("/api/v1/datasets/5151515151515151/cursor/events").status_code == 401
        with pytest.raises(websockets.exceptions.InvalidStatus) as denied:
            ws_client.connect(f"ws://{base}/viser/5151515151515151", subprotocols=[SUBPROTOCOL])
        assert denied.value.response.status_code == 403
        for kwargs in (
            {"uri": f"ws://{base}/viser/5151515151515151?token=s3cret"},
            {
                "uri": f"ws://{base}/viser/5151515151515151",
                "additional_headers": {"Cookie": "imulab_token=s3cret"},
            },
        ):
            with ws_client.connect(subprotocols=[SUBPROTOCOL], **kwargs) as ws:
                receive_until(ws, lambda m: m["type"] == "FrameMessage" and m["name"] == REF_NODE)


# -- the cursor --------------------------------------------------------------------------------


def test_cursor_post_get_clamp_and_validation(http: httpx.Client) -> None:
    moved = http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 4.0, "playing": False})
    assert moved.status_code == 200
    body = moved.json()
    assert body["t"] == 4.0 and body["source"] == "api" and body["playing"] is False
    assert body["t_min"] == 0.0 and body["t_max"] == pytest.approx(DURATION - 1.0 / RATE)
    assert http.get("/api/v1/datasets/5151515151515151/cursor").json()["t"] == 4.0
    clamped = http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 1e9}).json()
    assert clamped["t"] == pytest.approx(DURATION - 1.0 / RATE)
    for bad in ({"t": "nan"}, {"t": 1.0, "speed": 0}, {"t": 1.0, "colour": 1}, {}):
        response = http.post("/api/v1/datasets/5151515151515151/cursor", json=bad)
        assert response.status_code == 422, bad
    assert http.post("/api/v1/datasets/nope/cursor", json={"t": 1.0}).status_code == 404


def test_error_readout_at_the_cursor(live: tuple[str, object], http: httpx.Client) -> None:
    _, hub = live
    http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 4.0})
    readout = hub.view("5151515151515151").readout.content  # type: ignore[attr-defined]
    rows = dict(re.findall(r"\| (raw|filtered) \| ([^\n]*) \|", readout))
    assert [float(v) for v in rows["raw"].split(" | ")] == pytest.approx([5.0, 5.0, 0.0], abs=0.01)
    assert [float(v) for v in rows["filtered"].split(" | ")] == pytest.approx(
        [3.0, 0.0, 3.0], abs=0.01
    )


def _sse_reader(url: str, out: queue.Queue, stop: threading.Event) -> None:
    """Put ("status", code) then ("event", payload) per SSE message, until ``stop``."""
    with httpx.Client(timeout=10.0) as client, client.stream("GET", url) as response:
        out.put(("status", response.status_code))
        closer = threading.Thread(target=lambda: (stop.wait(), response.close()), daemon=True)
        closer.start()
        try:
            for line in response.iter_lines():
                if line.startswith("data: "):
                    out.put(("event", json.loads(line[6:])))
        except httpx.HTTPError:
            if not stop.is_set():
                raise


def test_viser_slider_moves_the_plot_cursor_over_sse(base: str, http: httpx.Client) -> None:
    http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 1.0, "playing": False})
    events: queue.Queue = queue.Queue()
    stop = threading.Event()
    reader = threading.Thread(
        target=_sse_reader,
        args=(f"http://{base}/api/v1/datasets/5151515151515151/cursor/events", events, stop),
        daemon=True,
    )
    reader.start()
    assert events.get(timeout=15) == ("status", 200)
    kind, state = events.get(timeout=15)
    assert state["source"] == "state" and state["t"] == 1.0
    with ws_client.connect(f"ws://{base}/viser/5151515151515151", subprotocols=[SUBPROTOCOL]) as ws:
        slider = receive_until(
            ws, lambda m: m["type"] == "GuiSliderMessage" and m["props"]["label"] == "Time (s)"
        )
        ws.send(CAMERA)
        ws.send(client_message("GuiUpdateMessage", uuid=slider["uuid"], updates={"value": 3.5}))
        kind, event = events.get(timeout=15)
        assert event == {"t": 3.5, "source": "viser", "playing": False, "speed": 1.0}
        moved = receive_until(ws, is_orientation(REF_NODE))  # the 3D view follows its slider
        expected = quat_axis_angle((0, 0, 1), yaw_deg_at(3.5))[0]
        assert angle_between_deg(np.array(moved["wxyz"]), expected) < 1e-6
    # a cursor move from the plots is not echoed back to them
    http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 2.0})
    with pytest.raises(queue.Empty):
        events.get(timeout=0.5)
    stop.set()


def _health_answers(http: httpx.Client, n: int = 40) -> int:
    """How many of n health requests (20 ms apart) the server answered with 200."""
    answered = 0
    for _ in range(n):
        answered += http.get("/api/v1/health").status_code == 200
        time.sleep(0.02)
    return answered


def _cursor_when(http: httpx.Client, predicate, timeout: float = 10.0) -> dict:
    """The dataset's cursor state once ``predicate`` holds of it (polled every 20 ms)."""
    deadline = time.monotonic() + timeout
    while True:
        state = http.get("/api/v1/datasets/5151515151515151/cursor").json()
        if predicate(state) or time.monotonic() > deadline:
            return state
        time.sleep(0.02)


def _cursor_rate(http: httpx.Client, over: float) -> float:
    """Seconds of log the playing cursor moves per second of wall clock, measured ``over`` s."""
    marks = []
    for pause in (0.0, over):
        time.sleep(pause)
        marks.append(
            (time.monotonic(), http.get("/api/v1/datasets/5151515151515151/cursor").json()["t"])
        )
    (w0, t0), (w1, t1) = marks
    return (t1 - t0) / (w1 - w0)


def test_play_speed_and_layout_controls_work_from_a_client(base: str, http: httpx.Client) -> None:
    http.post(
        "/api/v1/datasets/5151515151515151/cursor", json={"t": 0.0, "playing": False, "speed": 1.0}
    )
    gui: dict[str, dict] = {}

    def collect(m: dict) -> bool:
        if m["type"] in ("GuiButtonMessage", "GuiDropdownMessage"):
            gui[m["props"]["label"]] = m
        return {"Play", "Speed", "Layout"} <= set(gui)

    with ws_client.connect(f"ws://{base}/viser/5151515151515151", subprotocols=[SUBPROTOCOL]) as ws:
        receive_until(ws, collect)
        ws.send(CAMERA)
        ws.send(
            client_message("GuiUpdateMessage", uuid=gui["Speed"]["uuid"], updates={"value": "4x"})
        )
        ws.send(
            client_message("GuiUpdateMessage", uuid=gui["Play"]["uuid"], updates={"value": True})
        )
        sent = time.monotonic()
        # Polled, not slept: on a loaded machine the play message reached the loop late once.
        state = _cursor_when(http, lambda c: c["playing"] and c["t"] > 0.5)
        assert state["speed"] == 4.0
        assert state["t"] <= 4.0 * (time.monotonic() - sent) + 0.05  # never ahead of 4x
        assert 2.0 < _cursor_rate(http, over=1.0) < 6.0  # 4x, not 1x or 8x
        ws.send(
            client_message("GuiUpdateMessage", uuid=gui["Play"]["uuid"], updates={"value": True})
        )
        paused = _cursor_when(http, lambda c: not c["playing"])
        assert paused["playing"] is False
        ws.send(
            client_message(
                "GuiUpdateMessage", uuid=gui["Layout"]["uuid"], updates={"value": "overlaid"}
            )
        )
        moved = receive_until(
            ws, lambda m: m["type"] == "SetPositionMessage" and m["name"] == "/bodies/reference"
        )
        assert moved["position"] == [0.0, 0.0, 0.0]
        ws.send(
            client_message(
                "GuiUpdateMessage", uuid=gui["Layout"]["uuid"], updates={"value": "side by side"}
            )
        )
        back = receive_until(
            ws, lambda m: m["type"] == "SetPositionMessage" and m["name"] == "/bodies/reference"
        )
        assert back["position"] == [-sc.BODY_SPACING, 0.0, 0.0]  # west of the middle body


def test_playback_does_not_stall_the_event_loop(base: str, http: httpx.Client) -> None:
    http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 0.0, "playing": False})
    assert _health_answers(http) == 40
    started = http.post(
        "/api/v1/datasets/5151515151515151/cursor", json={"t": 0.0, "playing": True, "speed": 2.0}
    ).json()
    assert started["playing"] is True
    try:
        answered = _health_answers(http)
        state = http.get("/api/v1/datasets/5151515151515151/cursor").json()
    finally:
        http.post("/api/v1/datasets/5151515151515151/cursor", json={"t": 0.0, "playing": False})
    assert state["playing"] is True and state["t"] > 1.0  # playback ran during the requests
    # every request is answered while frames are sent; the latency goal is a benchmark's
    # (imulab bench --only serve), not a unit test's on a shared machine
    assert answered == 40


def test_playback_stops_at_the_end(http: httpx.Client) -> None:
    t_end = DURATION - 1.0 / RATE
    http.post(
        "/api/v1/datasets/5151515151515151/cursor",
        json={"t": t_end - 0.2, "playing": True, "speed": 4},
    )
    state = _cursor_when(http, lambda c: not c["playing"])
    assert state["playing"] is False and state["t"] == pytest.approx(t_end)


# -- the export --------------------------------------------------------------------------------


def decode_export(html: str) -> dict:
    match = re.search(r'window.__VISER_EMBED_DATA__="([A-Za-z0-9+/=]+)"', html)
    assert match, "no embedded scene"
    blob = base64.b64decode(match.group(1))
    inner_size = int.from_bytes(blob[:8], "little")
    inner = zstandard.ZstdDecompressor().decompress(blob[8:], max_output_size=inner_size)
    msgpack_len = int.from_bytes(inner[:8], "little")
    return msgspec.msgpack.decode(inner[8 : 8 + msgpack_len])


def test_export_is_a_standalone_playback_of_the_attitude(http: httpx.Client) -> None:
    response = http.get("/api/v1/datasets/5151515151515151/attitude3d.html", params={"fps": 10})
    assert response.status_code == 200
    assert (
        response.headers["content-disposition"]
        == 'attachment; filename="5151515151515151-attitude3d.html"'
    )
    html = response.text
    assert "<script" in html and "http://" not in html.split("</head>")[0].split("<script")[-1]
    recording = decode_export(html)
    assert recording["durationSeconds"] == pytest.approx(DURATION - 1.0 / RATE)
    names = {m.get("name") for _, m in recording["messages"]}
    assert {REF_NODE, sc.body_node("raw"), sc.body_node("filtered"), "/world/grid"} <= names
    frames = [(t, m["wxyz"]) for t, m in recording["messages"] if is_orientation(REF_NODE)(m)]
    # viser only records changes: the ramp (2 s to 6 s) gives one frame per 0.1 s
    ramp_times = np.array([t for t, _ in frames if 2.0 < t < 6.0])
    assert len(ramp_times) >= 39 and np.max(np.diff(ramp_times)) < 0.1 + 1e-9
    for t, wxyz in frames:
        expected = quat_axis_angle((0, 0, 1), yaw_deg_at(t))[0]
        assert angle_between_deg(np.array(wxyz), expected) < 1e-6, t
    assert http.get("/api/v1/datasets/nope/attitude3d.html").status_code == 404
    assert http.get("/api/v1/datasets/5151515151515151/attitude3d.html?fps=0").status_code == 422
