"""Regression tests of issue 15: each attack an outside audit made, reproduced against the app
(TestClient on 127.0.0.1 or a real uvicorn on a free loopback port), bounded in time and count.

The section titles follow the issue's numbered points.
"""

from __future__ import annotations

import asyncio
import functools
import gzip
import io
import json
import logging
import socket
import sys
import threading
import time
import tracemalloc
import zipfile
import zlib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
import uvicorn
import viser
import websockets
import websockets.asyncio.client
from fastapi import FastAPI
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).parent))
import corpus_attacks  # noqa: E402
import kit  # noqa: E402

from imulab import app as app_module  # noqa: E402
from imulab.api.serving import exposure_warning, uvicorn_options  # noqa: E402
from imulab.app import create_app  # noqa: E402
from imulab.errors import InputError  # noqa: E402
from imulab.io.loader import MAX_LINE_BYTES, load  # noqa: E402
from imulab.service.settings import MIB, TEXT_PER_UPLOAD, Settings  # noqa: E402
from imulab.service.store import check_id  # noqa: E402
from imulab.viz.server import VIEW_SECRET_HEADER  # noqa: E402

TOKEN = "attack-test-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
BASE = "http://127.0.0.1"
SUBPROTOCOL = f"viser-v{viser.__version__}"


@contextmanager
def client(tmp_path: Path, **kw: Any) -> Iterator[TestClient]:
    kw.setdefault("demo", False)
    settings = Settings(data_dir=tmp_path / "data", **kw)
    with TestClient(create_app(settings), raise_server_exceptions=False, base_url=BASE) as c:
        yield c


@contextmanager
def live(tmp_path: Path, **kw: Any) -> Iterator[tuple[str, FastAPI]]:
    """A real uvicorn (with imulab serve's connection options) on a free loopback port."""
    settings = Settings(data_dir=tmp_path / "data", demo=False, **kw)
    app = create_app(settings)
    port = kit.free_port()
    config = uvicorn.Config(
        app, host="127.0.0.1", port=port, log_level="warning", **uvicorn_options(settings)
    )
    server = uvicorn.Server(config)
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    base = f"http://127.0.0.1:{port}"
    try:
        kit.wait_health(base, timeout=30.0)
        yield base, app
    finally:
        server.should_exit = True
        thread.join(timeout=15.0)


def upload(c: TestClient | httpx.Client, blob: bytes, name: str = "a.csv", **kw: Any) -> Any:
    return c.post("/api/v1/datasets", files={"file": (name, blob, "text/csv")}, **kw)


def one_line(r: httpx.Response) -> str:
    """The detail of a refusal, checked to be one line under 1000 characters."""
    detail = r.json()["detail"]
    assert isinstance(detail, str) and "\n" not in detail and len(detail) <= 1000, detail[:200]
    return detail


@functools.cache
def gzip_stream(total: int, piece: bytes = b"0,") -> bytes:
    """gzip of ``total`` bytes of ``piece`` repeated, compressed in 16 MiB steps (cached)."""
    comp = zlib.compressobj(6, zlib.DEFLATED, 31)
    block = piece * ((16 << 20) // len(piece))
    out = [comp.compress(block) for _ in range(total // len(block))]
    return b"".join([*out, comp.flush()])


# ---------------------------------------------------------------- 1. decompression bombs


def test_gzip_bomb_stops_at_the_limit_with_bounded_memory() -> None:
    bomb = gzip_stream(1 << 30)  # 1 GiB of "0," in about 1 MB
    limit = 16 * MIB
    tracemalloc.start()
    started = time.perf_counter()
    with pytest.raises(InputError, match="decompresses to more than") as info:
        load(bomb, filename="bomb.csv.gz", max_rows=20_000_000, max_bytes=limit)
    elapsed = time.perf_counter() - started
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert info.value.status_code == 413
    assert peak < 3 * limit, f"peak {peak / MIB:.0f} MiB for a {limit / MIB:.0f} MiB limit"
    assert elapsed < 20.0, elapsed  # the whole GiB took 65 s before


def test_server_limit_derives_from_the_upload_limit(tmp_path: Path) -> None:
    settings = Settings(data_dir=tmp_path, max_upload_bytes=8 * MIB)
    assert settings.max_text_bytes == TEXT_PER_UPLOAD * 8 * MIB  # not 512 B x 20 M rows
    with client(tmp_path, max_upload_bytes=8 * MIB) as c:
        # a header, then rows without end: the decompressed-size limit stops it while streaming
        bomb = gzip.compress(b"t,acc_x,acc_y,acc_z\n") + gzip_stream(256 << 20, b"0,0,0,0\n")
        r = upload(c, bomb, "bomb.csv.gz")
        assert r.status_code == 413 and str(TEXT_PER_UPLOAD * 8 * MIB) in one_line(r)


def test_one_line_gzip_is_refused_while_streaming() -> None:
    line = gzip_stream(300 << 20, b"9" * 64)  # 300 MiB, no line break
    started = time.perf_counter()
    with pytest.raises(InputError, match="is longer than") as info:
        load(line, filename="line.csv.gz")
    assert time.perf_counter() - started < 20.0  # 94 s of CPU before
    assert info.value.status_code == 413
    with pytest.raises(InputError, match="is longer than"):
        load(b"9" * (MAX_LINE_BYTES + (2 << 20)), filename="plain.csv")


def test_nested_layers_share_one_budget() -> None:
    text = kit.log_csv(4000)  # ~ 300 kB of valid log
    nested = corpus_attacks.nested_zip_gzip(text)
    assert load(text, max_bytes=len(text) + 1000).n == 4000
    assert load(nested, max_bytes=3 * len(text)).n == 4000
    # the outer gzip yields the zip (the whole text, stored), the member the text again:
    # one budget of 1.5 x the text refuses what each layer alone would pass
    with pytest.raises(InputError, match="decompresses to more than"):
        load(nested, max_bytes=int(1.5 * len(text)))


def test_health_stays_responsive_during_a_bomb(tmp_path: Path) -> None:
    with live(tmp_path, max_upload_bytes=64 * MIB) as (base, _app):
        bomb = gzip_stream(1 << 30)
        worst = 0.0
        done = threading.Event()

        def send() -> None:
            try:
                httpx.post(f"{base}/api/v1/datasets?filename=b.csv.gz", content=bomb, timeout=60)
            finally:
                done.set()

        sender = threading.Thread(target=send)
        sender.start()
        polls = 0
        while not done.is_set() and polls < 300:
            started = time.perf_counter()
            assert httpx.get(f"{base}/api/v1/health", timeout=10).status_code == 200
            worst = max(worst, time.perf_counter() - started)
            polls += 1
            time.sleep(0.02)
        sender.join(timeout=60)
        assert worst < 2.0, worst  # stalled 4.7 s before


# ---------------------------------------------------------------- 2. the viser servers


async def _first_frame(port: int, headers: dict[str, str]) -> str:
    """ "frame" when the viser server sends anything, "closed <code>" when it closes first."""
    async with websockets.asyncio.client.connect(
        f"ws://127.0.0.1:{port}/",
        subprotocols=[websockets.Subprotocol(SUBPROTOCOL)],
        origin=websockets.Origin("http://evil.example"),
        additional_headers=headers,
        open_timeout=10,
        max_size=None,
    ) as ws:
        try:
            await asyncio.wait_for(ws.recv(), 10)
        except websockets.exceptions.ConnectionClosed as exc:
            return f"closed {exc.rcvd.code if exc.rcvd else None}"
        return "frame"


def test_viser_server_refuses_a_direct_connection(tmp_path: Path) -> None:
    with client(tmp_path, token=TOKEN) as c:
        dataset_id = upload(c, kit.log_csv(500), headers=AUTH).json()["dataset"]["id"]
        assert c.get(f"/viser/{dataset_id}/", headers=AUTH).status_code == 200
        view = c.app.state.viser_hub.view(dataset_id)  # type: ignore[attr-defined]
        assert asyncio.run(_first_frame(view.port, {})) == "closed 1008"
        wrong = {VIEW_SECRET_HEADER: "x" * len(view.secret)}
        assert asyncio.run(_first_frame(view.port, wrong)) == "closed 1008"
        # the oracle can pass: with the view's secret (what the relay sends) the scene streams
        assert asyncio.run(_first_frame(view.port, {VIEW_SECRET_HEADER: view.secret})) == "frame"


# ---------------------------------------------------------------- 3. cross-site, rebinding


def test_cross_origin_writes_are_refused_without_a_token(tmp_path: Path) -> None:
    evil = {"Origin": "http://evil.example"}
    with client(tmp_path) as c:
        r = upload(c, kit.log_csv(300), headers=evil)
        assert r.status_code == 403, r.text
        r = c.post(
            "/api/v1/datasets?filename=a.csv",
            content=kit.log_csv(300),
            headers={**evil, "Content-Type": "text/plain"},
        )
        assert r.status_code == 403
        assert c.get("/api/v1/datasets").json()["datasets"] == []
        ok = upload(c, kit.log_csv(300), headers={"Origin": BASE})  # same origin
        assert ok.status_code == 201
        ds = ok.json()["dataset"]["id"]
        r = c.post(f"/api/v1/datasets/{ds}/filter", headers={"Sec-Fetch-Site": "cross-site"})
        assert r.status_code == 403
        r = c.post(f"/api/v1/datasets/{ds}/filter", headers={"Origin": "null"})
        assert r.status_code == 403
        assert c.get(f"/api/v1/datasets/{ds}/runs").json()["runs"] == []
        assert c.delete(f"/api/v1/datasets/{ds}", headers=evil).status_code == 403
        assert c.get(f"/api/v1/datasets/{ds}").status_code == 200
        # a cross-origin read gets no CORS header, so the page cannot read it: allowed
        assert c.get("/api/v1/datasets", headers=evil).status_code == 200


def test_foreign_host_header_is_refused(tmp_path: Path) -> None:
    rebinding = {"Host": "evil.example:8801"}
    with client(tmp_path, allowed_hosts=("imu.lan",), bind_host="10.1.2.3") as c:
        ds = upload(c, kit.log_csv(300)).json()["dataset"]["id"]
        assert c.get("/api/v1/datasets", headers=rebinding).status_code == 400
        assert c.delete(f"/api/v1/datasets/{ds}", headers=rebinding).status_code == 400
        assert c.get(f"/api/v1/datasets/{ds}").status_code == 200
        for host in ("localhost:8000", "127.0.0.1", "[::1]:8000", "imu.lan:80", "10.1.2.3"):
            assert c.get("/api/v1/health", headers={"Host": host}).status_code == 200, host
    with client(tmp_path, allowed_hosts=("*",)) as c:
        assert c.get("/api/v1/health", headers=rebinding).status_code == 200
    env = Settings.from_env({"IMULAB_ALLOWED_HOSTS": " imu.lan, Lab.Example ,"})
    assert env.allowed_hosts == ("imu.lan", "lab.example")


def _ws_handshake(port: int, path: str, host: bytes) -> bytes:
    """The status line the server answers a websocket handshake naming ``host`` (and an
    Origin on that host, as a rebinding page's would be) with."""
    with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
        s.sendall(
            b"GET " + path.encode() + b" HTTP/1.1\r\nHost: " + host + b"\r\n"
            b"Upgrade: websocket\r\nConnection: Upgrade\r\n"
            b"Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==\r\nSec-WebSocket-Version: 13\r\n"
            b"Origin: http://" + host + b"\r\n"
            b"Sec-WebSocket-Protocol: " + SUBPROTOCOL.encode() + b"\r\n\r\n"
        )
        return s.recv(200).split(b"\r\n")[0]


def test_rebinding_websocket_is_refused(tmp_path: Path) -> None:
    """A rebinding page's websocket is same-origin by its own Host: only the Host check stops
    it from streaming the scene."""
    with live(tmp_path) as (base, _app), httpx.Client(base_url=base) as c:
        port = int(base.rsplit(":", 1)[1])
        ds = upload(c, kit.log_csv(300)).json()["dataset"]["id"]
        assert _ws_handshake(port, f"/viser/{ds}", b"evil.example:8801").startswith(b"HTTP/1.1 403")
        ok = _ws_handshake(port, f"/viser/{ds}", f"127.0.0.1:{port}".encode())
        assert ok.startswith(b"HTTP/1.1 101"), ok


def test_exposed_bind_without_a_token_warns() -> None:
    assert exposure_warning("0.0.0.0", None) is not None
    assert "IMULAB_TOKEN" in (exposure_warning("192.168.1.5", None) or "")
    assert exposure_warning("0.0.0.0", "t0ken") is None
    assert exposure_warning("127.0.0.1", None) is None
    dockerfile = (kit.REPO / "Dockerfile").read_text()
    assert "0.0.0.0" in dockerfile and "IMULAB_TOKEN" in dockerfile


# ---------------------------------------------------------------- 4. dry-run uploads


def _dry(c: TestClient, n: int = 300) -> str:
    r = upload(c, kit.log_csv(n), params={"dry_run": "1"})
    assert r.status_code == 200, r.text
    return str(r.json()["upload_id"])


def test_confirm_is_idempotent(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        upload_id = _dry(c)
        first = c.post(f"/api/v1/uploads/{upload_id}/confirm", json={})
        second = c.post(f"/api/v1/uploads/{upload_id}/confirm", json={})
        assert first.status_code == 201 and second.status_code == 200
        assert first.json()["dataset"]["id"] == second.json()["dataset"]["id"]
        assert second.json()["already_confirmed"] is True
        assert len(c.get("/api/v1/datasets").json()["datasets"]) == 1


def test_concurrent_confirms_store_one_dataset(tmp_path: Path) -> None:
    with live(tmp_path) as (base, _app), httpx.Client(base_url=base, timeout=30) as c:
        r = upload(c, kit.log_csv(2000), params={"dry_run": "1"})
        upload_id = r.json()["upload_id"]

        async def both() -> list[httpx.Response]:
            async with httpx.AsyncClient(base_url=base, timeout=30) as ac:
                url = f"/api/v1/uploads/{upload_id}/confirm"
                return list(await asyncio.gather(*(ac.post(url, json={}) for _ in range(4))))

        answers = asyncio.run(both())
        assert sorted(a.status_code for a in answers) == [200, 200, 200, 201]
        assert len({a.json()["dataset"]["id"] for a in answers}) == 1
        assert len(c.get("/api/v1/datasets").json()["datasets"]) == 1


def test_dry_runs_expire_while_running(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(app_module, "SWEEP_S", 0.2)
    with client(tmp_path, upload_ttl_s=1.0) as c:
        upload_id = _dry(c)
        listed = c.get("/api/v1/uploads").json()
        assert [u["upload_id"] for u in listed["uploads"]] == [upload_id]
        time.sleep(1.6)
        r = c.post(f"/api/v1/uploads/{upload_id}/confirm", json={})
        assert r.status_code == 404
        deadline = time.monotonic() + 5
        while any((tmp_path / "data" / "uploads").iterdir()) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not any((tmp_path / "data" / "uploads").iterdir())  # swept, no restart
        assert c.get("/api/v1/uploads").json()["uploads"] == []


def test_dry_runs_have_a_quota(tmp_path: Path) -> None:
    with client(tmp_path, max_pending_uploads=2) as c:
        first = _dry(c)
        _dry(c)
        r = upload(c, kit.log_csv(300), params={"dry_run": "1"})
        assert r.status_code == 429 and "confirm or discard" in one_line(r)
        assert c.delete(f"/api/v1/uploads/{first}").status_code == 204
        _dry(c)
    with client(tmp_path / "b", max_pending_bytes=30_000) as c:
        _dry(c, 200)  # ~ 14 kB
        r = upload(c, kit.log_csv(300), params={"dry_run": "1"})
        assert r.status_code == 429


# ---------------------------------------------------------------- 5. slow clients


def test_unfinished_headers_are_cut(tmp_path: Path) -> None:
    with live(tmp_path, header_timeout_s=1.0) as (base, _app):
        port = int(base.rsplit(":", 1)[1])
        socks = []
        for _ in range(20):
            s = socket.create_connection(("127.0.0.1", port), timeout=8)
            s.sendall(b"GET /api/v1/health HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: ")
            socks.append(s)
        started = time.monotonic()
        for s in socks:
            assert s.recv(100) == b""  # closed by the server (a timeout would raise)
            s.close()
        assert time.monotonic() - started < 6.0
        assert httpx.get(f"{base}/api/v1/health").status_code == 200


def test_websockets_outlive_the_header_timeout(tmp_path: Path) -> None:
    with live(tmp_path, header_timeout_s=1.0) as (base, _app):
        with httpx.Client(base_url=base, timeout=30) as c:
            ds = upload(c, kit.log_csv(500)).json()["dataset"]["id"]

        async def hold() -> str:
            url = base.replace("http://", "ws://") + f"/viser/{ds}"
            async with websockets.asyncio.client.connect(
                url, subprotocols=[websockets.Subprotocol(SUBPROTOCOL)], max_size=None
            ) as ws:
                await asyncio.wait_for(ws.recv(), 10)
                await asyncio.sleep(2.5)  # past the header deadline
                await asyncio.wait_for(ws.ping(), 5)
                return "open"

        assert asyncio.run(hold()) == "open"


def test_connection_limit_answers_503(tmp_path: Path) -> None:
    """Slow uploads past ``max_connections`` are answered 503 at once (and closed) instead of
    holding a file descriptor each until the process runs out (500 "Too many open files")."""
    with live(tmp_path, max_connections=4, body_idle_s=20.0) as (base, _app):
        port = int(base.rsplit(":", 1)[1])
        held = []
        for _ in range(10):
            s = socket.create_connection(("127.0.0.1", port), timeout=10)
            s.sendall(
                b"POST /api/v1/datasets?filename=a.csv HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Length: 100000\r\n\r\nt,acc_x"
            )
            held.append(s)
        answers = []
        deadline = time.monotonic() + 3.0  # shared: a refusal is sent at once, but a loaded
        for s in held:  # machine may take a while; the held ones never answer
            s.settimeout(max(0.05, deadline - time.monotonic()))
            try:
                answers.append(s.recv(100)[:12])
            except TimeoutError:
                answers.append(b"")  # still being received
        refused = [a for a in answers if a]
        assert len(refused) >= 6 and set(refused) == {b"HTTP/1.1 503"}, answers
        for s in held:
            s.close()
        deadline = time.monotonic() + 10
        while httpx.get(f"{base}/api/v1/health", timeout=10).status_code != 200:
            assert time.monotonic() < deadline
            time.sleep(0.2)


def test_slow_body_gets_408(tmp_path: Path) -> None:
    with live(tmp_path, body_idle_s=5.0, min_body_rate=1000.0, body_grace_s=1.0) as (base, _a):
        port = int(base.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(
                b"POST /api/v1/datasets?filename=a.csv HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Type: text/csv\r\nContent-Length: 100000\r\n\r\n"
            )
            answer = b""
            started = time.monotonic()
            while time.monotonic() - started < 10 and b"\r\n\r\n" not in answer:
                try:
                    s.sendall(b"t")
                except OSError:
                    pass
                s.settimeout(0.3)
                try:
                    answer += s.recv(4096)
                except TimeoutError:
                    continue
            assert answer.startswith(b"HTTP/1.1 408"), answer[:200]
            assert time.monotonic() - started < 6.0


def test_stalled_body_gets_408(tmp_path: Path) -> None:
    with live(tmp_path, body_idle_s=1.0) as (base, _app):
        port = int(base.rsplit(":", 1)[1])
        with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
            s.sendall(
                b"POST /api/v1/datasets?filename=a.csv HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                b"Content-Length: 5000\r\n\r\nt,acc_x"
            )
            assert s.recv(4096).startswith(b"HTTP/1.1 408")


def test_client_disconnect_is_one_log_line(
    tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    caplog.set_level(logging.INFO)
    with live(tmp_path) as (base, _app):
        port = int(base.rsplit(":", 1)[1])
        for _ in range(3):
            with socket.create_connection(("127.0.0.1", port), timeout=10) as s:
                s.sendall(
                    b"POST /api/v1/datasets?filename=a.csv HTTP/1.1\r\nHost: 127.0.0.1\r\n"
                    b"Content-Length: 100000\r\n\r\nt,acc_x,acc_y\n"
                )
                time.sleep(0.2)
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            if sum("client disconnected" in r.getMessage() for r in caplog.records) >= 3:
                break
            time.sleep(0.1)
    gone = [r for r in caplog.records if "client disconnected" in r.getMessage()]
    assert len(gone) == 3
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged"


def test_endless_json_body_is_cut_at_1_mib(tmp_path: Path) -> None:
    """FastAPI reads a JSON body whole: an endless chunked POST /filter is stopped (413)."""
    with live(tmp_path) as (base, _app), httpx.Client(base_url=base, timeout=30) as c:
        ds = upload(c, kit.log_csv(300)).json()["dataset"]["id"]
        sent = 0

        def endless() -> Iterator[bytes]:
            nonlocal sent
            yield b'{"preset": "thesis", "x": "'
            while sent < 512 << 20:  # bounded: 512 MiB at most
                sent += 1 << 16
                yield b"a" * (1 << 16)
            yield b'"}'

        head = {"Content-Type": "application/json"}
        r = c.post(f"/api/v1/datasets/{ds}/filter", content=endless(), headers=head)
        assert r.status_code == 413 and "over 1048576 bytes" in one_line(r)
        assert sent < 64 << 20, sent  # stopped near the limit, not drained
        declared = c.post(f"/api/v1/datasets/{ds}/filter", content=b" " * (2 << 20), headers=head)
        assert declared.status_code == 413
        assert c.get(f"/api/v1/datasets/{ds}/runs").json()["runs"] == []


# ---------------------------------------------------------------- 6. a deleted dataset's view


def test_deleted_dataset_view_is_stopped(tmp_path: Path) -> None:
    with live(tmp_path) as (base, _app), httpx.Client(base_url=base, timeout=30) as c:
        ds = upload(c, kit.log_csv(500)).json()["dataset"]["id"]
        assert c.get(f"/viser/{ds}/").status_code == 200
        assert c.get(f"/api/v1/datasets/{ds}/cursor").status_code == 200

        async def relay_until_closed() -> str:
            url = base.replace("http://", "ws://") + f"/viser/{ds}"
            async with websockets.asyncio.client.connect(
                url, subprotocols=[websockets.Subprotocol(SUBPROTOCOL)], max_size=None
            ) as ws:
                await asyncio.wait_for(ws.recv(), 10)  # the scene streams
                await asyncio.to_thread(c.delete, f"/api/v1/datasets/{ds}")
                try:
                    while True:
                        await asyncio.wait_for(ws.recv(), 10)
                except websockets.exceptions.ConnectionClosed:
                    return "closed"
                except TimeoutError:
                    return "still open"

        assert asyncio.run(relay_until_closed()) == "closed"
        assert c.get(f"/api/v1/datasets/{ds}/cursor").status_code == 404
        assert c.post(f"/api/v1/datasets/{ds}/cursor", json={"t": 1.0}).status_code == 404
        assert c.get(f"/viser/{ds}/").status_code == 404


# ---------------------------------------------------------------- 7. token edge cases


@pytest.mark.parametrize(
    ("path", "query_counts"),
    [
        ("/viser/{ds}/", True),  # an iframe: no header possible
        ("/api/v1/datasets/{ds}/attitude3d.html", True),  # a download link
        ("/api/v1/datasets/{ds}/cursor", False),  # fetch sends the header
        ("/api/v1/datasets/{ds}", False),
    ],
)
def test_odd_tokens_are_401_not_500(tmp_path: Path, path: str, query_counts: bool) -> None:
    with client(tmp_path, token=TOKEN) as c:
        ds = upload(c, kit.log_csv(300), headers=AUTH).json()["dataset"]["id"]
        url = path.format(ds=ds)
        assert c.get(url, headers=AUTH).status_code == 200
        assert c.get(url + "?token=%C3%A9").status_code == 401
        assert c.get(url, headers={"Authorization": b"Bearer \xe9t\xe9"}).status_code == 401
        assert c.get(url, headers={"Cookie": b"imulab_token=\xe9"}).status_code == 401
        # a wrong header is refused even beside a valid ?token= (as /api always did)
        wrong = {"Authorization": "Bearer wrong"}
        assert c.get(url, params={"token": TOKEN}, headers=wrong).status_code == 401
        assert c.get(url, params={"token": TOKEN}).status_code == (200 if query_counts else 401)
        c.cookies.set("imulab_token", TOKEN)
        assert c.get(url).status_code == 200
        c.cookies.clear()


# ---------------------------------------------------------------- 8. time bases


def test_broken_time_bases_are_clear_400s(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        r = upload(c, corpus_attacks.tiny_time_steps(), "tiny.csv")
        assert r.status_code == 400 and "sample rate" in one_line(r)
        no_time = kit.log_csv(300).decode().split("\n")
        body = "\n".join(",".join(line.split(",")[1:]) for line in no_time).encode()
        for rate in (1e-308, 1e308, 0, -5):
            r = upload(c, body, data={"mapping": json.dumps({"t": None, "rate": rate})})
            assert r.status_code == 400, (rate, r.text)
            assert "rate" in one_line(r) and "already exists" not in r.json()["detail"]
        r = upload(c, body, data={"mapping": json.dumps({"t": None, "rate": 200.0})})
        assert r.status_code == 201 and r.json()["dataset"]["rate"] == pytest.approx(200.0)
        assert len(c.get("/api/v1/datasets").json()["datasets"]) == 1


# ---------------------------------------------------------------- 9. other 500s from input


def test_deep_mapping_is_400(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        r = upload(c, kit.log_csv(300), data={"mapping": "[" * 30_000})
        assert r.status_code == 400 and "nested" in one_line(r)
        upload_id = _dry(c)
        deep = '{"mapping": {"units": ' + "[" * 30_000 + "]" * 30_000 + "}}"
        r = c.post(
            f"/api/v1/uploads/{upload_id}/confirm",
            content=deep,
            headers={"Content-Type": "application/json"},
        )
        assert 400 <= r.status_code < 500, r.text[:200]


def test_huge_noise_is_refused_and_no_run_kept(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        ds = upload(c, kit.log_csv(500)).json()["dataset"]["id"]
        for tuning in ({"r": 1e308}, {"q": 1e308, "r": 1e308}, {"q": 1e13}):
            body = {"preset": "noise-model", "sensors": {"gyr": tuning}}
            r = c.post(f"/api/v1/datasets/{ds}/filter", json=body)
            assert 400 <= r.status_code < 500, (tuning, r.text)
            assert "at most" in one_line(r)
        assert c.get(f"/api/v1/datasets/{ds}/runs").json()["runs"] == []
        body = {"preset": "noise-model", "sensors": {"gyr": {"q": 1e12, "r": 1e12}}}
        r = c.post(f"/api/v1/datasets/{ds}/filter", json=body)
        assert r.status_code == 201, r.text  # the documented maximum itself works


# ---------------------------------------------------------------- 10. multipart framing


def _multipart(parts: list[tuple[str, str | None, bytes]], close: bool = True) -> bytes:
    out = b""
    for name, filename, data in parts:
        disp = f'form-data; name="{name}"' + (f'; filename="{filename}"' if filename else "")
        out += f"--XyZ\r\nContent-Disposition: {disp}\r\n\r\n".encode() + data + b"\r\n"
    return out + (b"--XyZ--\r\n" if close else b"")


def test_two_file_parts_and_a_missing_closing_boundary(tmp_path: Path) -> None:
    head = {"Content-Type": "multipart/form-data; boundary=XyZ"}
    log = kit.log_csv(300)
    with client(tmp_path) as c:
        two = _multipart([("file", "a.csv", log), ("file", "b.csv", log[40:])])
        r = c.post("/api/v1/datasets", content=two, headers=head)
        assert r.status_code == 400 and "more than one" in one_line(r)
        cut = _multipart([("file", "a.csv", log)], close=False)
        r = c.post("/api/v1/datasets", content=cut, headers=head)
        assert r.status_code == 400 and "closing boundary" in one_line(r)
        assert c.get("/api/v1/datasets").json()["datasets"] == []
        whole = c.post(
            "/api/v1/datasets", content=_multipart([("file", "a.csv", log)]), headers=head
        )
        assert whole.status_code == 201  # the same framing, complete, is stored


# ---------------------------------------------------------------- 11. unbounded text


def test_zip_with_many_members_is_a_short_400(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        r = upload(c, corpus_attacks.many_members(20_000), "many.zip")
        assert r.status_code == 400 and "more than 1000" in one_line(r)


def test_duplicate_column_warning_is_capped(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        r = upload(c, corpus_attacks.duplicate_columns(200_000), "dups.csv")
        assert r.status_code == 201, r.text[:300]
        listing = c.get("/api/v1/datasets")
        assert len(listing.content) < 20_000, len(listing.content)  # 1.4 MB before
        warnings = listing.json()["datasets"][0]["warnings"]
        assert any("ignored duplicate columns" in w for w in warnings)
        assert all(len(w) <= 300 for w in warnings)
        assert len(json.dumps(r.json())) < 40_000


def test_every_warning_list_is_capped(tmp_path: Path) -> None:
    from imulab.service.store import MAX_WARNINGS, capped_warnings

    many = [f"warning {i} " + "x" * 1000 for i in range(500)]
    capped = capped_warnings(many)
    assert len(capped) == MAX_WARNINGS and "481 more warnings" in capped[-1]
    assert all(len(w) <= 300 for w in capped)


# ---------------------------------------------------------------- 12. homoglyphs, CR only


@pytest.mark.parametrize(
    ("spelling", "words", "sensors"),
    [
        ("\u0430cc", ("CYRILLIC", "not used"), ["gyr"]),  # mixed script: flagged, not guessed
        ("\uff41\uff43\uff43", ("fullwidth", "read as"), ["acc", "gyr"]),  # NFKC: acc_x
    ],
)
def test_lookalike_headers_are_named_in_a_warning(
    tmp_path: Path, spelling: str, words: tuple[str, ...], sensors: list[str]
) -> None:
    with client(tmp_path) as c:
        r = upload(c, corpus_attacks.lookalike_header(spelling), "look.csv")
        assert r.status_code == 201, r.text
        warnings = r.json()["dataset"]["warnings"]
        hit = [w for w in warnings if f"{spelling}_x" in w]
        assert hit and "'acc_x'" in hit[0], warnings
        assert all(word in hit[0] for word in words), hit
        assert r.json()["dataset"]["sensors"] == sensors
        if sensors == ["acc", "gyr"]:
            assert r.json()["dataset"]["mapping"]["acc_x"] == f"{spelling}_x"


def test_cr_only_line_ends_are_read() -> None:
    log = load(corpus_attacks.cr_only(), filename="mac.csv")
    assert log.n == 200 and log.rate == pytest.approx(100.0)


# ---------------------------------------------------------------- 13. CPU outside the jobs


def test_3d_tracks_are_one_job_per_dataset(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import imulab.service.tracks as tracks

    calls: list[str] = []
    real = tracks.estimate_attitude

    def counted(*args: Any, **kw: Any) -> Any:
        calls.append(threading.current_thread().name)
        return real(*args, **kw)

    monkeypatch.setattr(tracks, "estimate_attitude", counted)  # counts, then runs the real one
    with client(tmp_path) as c:
        ds = upload(c, kit.log_csv(3000)).json()["dataset"]["id"]
        for _ in range(3):
            assert c.get(f"/viser/{ds}/").status_code == 200
        assert c.get(f"/api/v1/datasets/{ds}/attitude3d.html").status_code == 200
        assert len(calls) == 1, calls
        assert calls[0].startswith("imulab-job"), calls  # within the job limit
        kinds = [j["kind"] for j in c.app.state.services.store._query("SELECT kind FROM jobs")]  # type: ignore[attr-defined]
        assert kinds == ["attitude3d"]


def test_job_event_stream_does_not_poll(tmp_path: Path) -> None:
    with live(tmp_path) as (base, app):
        services = app.state.services
        release = threading.Event()
        job_id = services.jobs.submit("test-wait", lambda ctx: release.wait(10))
        reads = 0
        real_get = services.jobs.get

        def counted(jid: str) -> dict[str, Any]:
            nonlocal reads
            reads += 1
            return real_get(jid)

        services.jobs.get = counted
        try:
            with httpx.stream("GET", f"{base}/api/v1/jobs/{job_id}/events", timeout=10) as r:
                lines = r.iter_lines()
                assert next(lines).startswith("event:")
                time.sleep(1.5)
                idle_reads = reads
                release.set()
                rest = [ln for ln in lines]
        finally:
            services.jobs.get = real_get
        assert idle_reads <= 3, idle_reads  # 10 a second before
        assert any("event: end" in ln for ln in rest)


# ---------------------------------------------------------------- 14. smaller ones


def test_docs_are_served_offline_with_security_headers(tmp_path: Path) -> None:
    with client(tmp_path) as c:
        page = c.get("/docs")
        assert page.status_code == 200
        assert "cdn." not in page.text and "/vendor/swagger/swagger-ui-bundle.js" in page.text
        js = c.get("/vendor/swagger/swagger-ui-bundle.js")
        assert js.status_code == 200 and len(js.content) > 100_000
        assert c.get("/vendor/swagger/..%2Fsecret").status_code == 404
        for url in ("/", "/docs", "/api/v1/health"):
            r = c.get(url)
            assert r.headers["x-frame-options"] == "SAMEORIGIN", url
            assert "frame-ancestors 'self'" in r.headers["content-security-policy"], url


def test_id_pattern_is_anchored(tmp_path: Path) -> None:
    for evil in ("demo\n", "0123456789abcdef\n", "demo\x00"):
        with pytest.raises(InputError):
            check_id(evil)
    with client(tmp_path, demo=True) as c:
        assert c.get("/api/v1/datasets/demo").status_code == 200
        r = c.get("/api/v1/datasets/demo%0A")
        assert r.status_code == 404 and "no dataset" in r.json()["detail"]


def test_filter_job_of_a_deleted_dataset_is_not_done(tmp_path: Path) -> None:
    with client(tmp_path, job_threshold_samples=100) as c:
        services = c.app.state.services  # type: ignore[attr-defined]
        ds = upload(c, kit.log_csv(20_000)).json()["dataset"]["id"]
        started = threading.Event()
        original = services.jobs.submit

        def submit_and_delete_on_start(kind: str, fn: Any, **kw: Any) -> str:
            def wrapped(ctx: Any) -> None:
                real_progress = ctx.progress

                def progress(fraction: float, message: str) -> None:
                    if not started.is_set():  # mid-run: the samples are read, filtering starts
                        services.store.delete_dataset(ds)
                        started.set()
                    real_progress(fraction, message)

                ctx.progress = progress
                fn(ctx)

            return str(original(kind, wrapped, **kw))

        services.jobs.submit = submit_and_delete_on_start
        r = c.post(f"/api/v1/datasets/{ds}/filter", json={})
        services.jobs.submit = original
        assert r.status_code == 202, r.text
        state = services.jobs.wait(r.json()["job_id"], timeout=60)
        assert started.is_set()
        assert state["status"] in ("failed", "cancelled"), state
        assert "deleted while it ran" in (state["error"] or ""), state


# ---------------------------------------------------------------- the attack corpus


@pytest.mark.parametrize("case", corpus_attacks.cases(), ids=lambda k: k.name)
def test_attack_corpus(tmp_path: Path, case: Any) -> None:
    with client(tmp_path, max_upload_bytes=64 * MIB) as c:
        r = upload(c, case.data, case.filename)
        if case.expected == "reject":
            assert 400 <= r.status_code < 500, (r.status_code, r.text[:300])
            detail = one_line(r)
            assert "internal error" not in detail
            for word in case.words:
                assert word in detail, (word, detail)
            assert c.get("/api/v1/datasets").json()["datasets"] == []
        else:
            assert r.status_code == 201, r.text[:300]
            text = " ".join(r.json()["dataset"]["warnings"])
            for word in case.words:
                assert word in text, (word, text[:300])
        assert c.get("/api/v1/health").status_code == 200
        assert not any((tmp_path / "data" / "tmp").iterdir())


@pytest.mark.parametrize("case", corpus_attacks.cases(), ids=lambda k: k.name)
def test_attack_corpus_through_the_loader(case: Any) -> None:
    """The same cases as the CLI reads them (no upload limit, ``load`` defaults): refused ones
    raise InputError with a short message, accepted ones load."""
    if case.expected == "reject":
        with pytest.raises(InputError) as info:
            load(case.data, filename=case.filename)
        assert len(str(info.value)) <= 1000 and "\n" not in str(info.value)
    else:
        assert load(case.data, filename=case.filename).n >= 10


def test_zip_helper_writes_members() -> None:  # the generator itself, so the cases mean it
    with zipfile.ZipFile(io.BytesIO(corpus_attacks.many_members(5))) as z:
        assert len(z.infolist()) == 5
    assert gzip.decompress(gzip_stream(32 << 20)) == b"0," * (16 << 20)
    assert np.isfinite(load(corpus_attacks.cr_only()).t).all()
