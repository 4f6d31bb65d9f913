"""Security: loopback by default, the access token on every route, ids that cannot reach outside
the data directory, the limits of the settings, CORS closed, exports no spreadsheet executes.

Decision (documented in docs/reliability.md): ``GET /api/v1/health`` answers without the token,
so that a container HEALTHCHECK or a load balancer probe works on a protected server; it reveals
only the version, the limits and whether a token is required. Every other /api/v1 route, the
viser page and its websocket refuse a request without the token.
"""

from __future__ import annotations

import asyncio
import csv
import io
import json
import socket
import sqlite3
import sys
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
import websockets
import websockets.asyncio.client
from fastapi.routing import APIRoute, APIWebSocketRoute
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).parent))
import kit  # noqa: E402

from imulab.app import create_app  # noqa: E402
from imulab.cli import build_parser  # noqa: E402
from imulab.service.settings import Settings  # noqa: E402

TOKEN = "s3cret-token-for-tests"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
OPEN_ROUTES = {("GET", "/api/v1/health")}


def test_serve_binds_loopback_by_default() -> None:
    args = build_parser().parse_args(["serve"])
    assert args.host == "127.0.0.1"


def _outward_address() -> str | None:
    """This machine's address on its default route (no packet is sent), or None."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.connect(("192.0.2.1", 9))  # TEST-NET-1 (RFC 5737): a route lookup, nothing sent
            addr = str(s.getsockname()[0])
        except OSError:
            return None
    return None if addr.startswith("127.") or addr == "0.0.0.0" else addr


def test_serve_is_not_reachable_from_outside(tmp_path: Path) -> None:
    """A real ``imulab serve`` without --host answers on 127.0.0.1 and refuses connections on
    the machine's other address."""
    addr = _outward_address()
    if addr is None:
        pytest.skip("this machine has no non-loopback IPv4 address to try")
    server = kit.ServeProcess(tmp_path / "data").start()
    try:
        assert httpx.get(f"{server.base}/api/v1/health", timeout=5).status_code == 200
        with pytest.raises(OSError), socket.create_connection((addr, server.port), timeout=3):
            pass
    finally:
        server.stop()


# ---------------------------------------------------------------- token on every route


class Protected:
    def __init__(
        self, base: str, app_routes: list[Any], ids: dict[str, str], http: httpx.Client
    ) -> None:
        self.base, self.routes, self.ids, self.http = base, app_routes, ids, http


@pytest.fixture(scope="module")
def protected(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Protected]:
    data_dir = tmp_path_factory.mktemp("token") / "data"
    settings = Settings(data_dir=data_dir, demo=False, token=TOKEN, job_threshold_samples=100)
    app = create_app(settings)
    routes = list(app.routes)
    with kit.uvicorn_thread(settings) as base, httpx.Client(base_url=base, timeout=30) as c:
        r = c.post(
            "/api/v1/datasets",
            files={"file": ("a.csv", kit.log_csv(1500), "text/csv")},
            headers=AUTH,
        )
        assert r.status_code == 201, r.text
        dataset_id = r.json()["dataset"]["id"]
        r = c.post(f"/api/v1/datasets/{dataset_id}/filter", json={}, headers=AUTH)
        assert r.status_code in (201, 202), r.text
        run_id, job_id = r.json()["run_id"], r.json()["job_id"]
        deadline = time.monotonic() + 30
        while c.get(f"/api/v1/runs/{run_id}", headers=AUTH).json()["status"] != "done":
            assert time.monotonic() < deadline, "filter job did not finish"
            time.sleep(0.1)
        r = c.post(
            "/api/v1/datasets",
            params={"dry_run": "1"},
            files={"file": ("b.csv", kit.log_csv(500), "text/csv")},
            headers=AUTH,
        )
        upload_id = r.json()["upload_id"]
        ids = {"dataset_id": dataset_id, "run_id": run_id, "job_id": job_id, "upload_id": upload_id}
        yield Protected(base, routes, ids, c)


def _flatten(routes: list[Any], prefix: str = "") -> Iterator[tuple[str, Any]]:
    """(full path, route) of every route, through included routers (FastAPI >= 0.160 keeps
    them nested)."""
    for route in routes:
        if hasattr(route, "original_router"):
            sub = str(getattr(route.include_context, "prefix", "") or "")
            yield from _flatten(route.original_router.routes, prefix + sub)
        else:
            yield prefix + str(getattr(route, "path", "")), route


def _http_routes(p: Protected) -> list[tuple[str, str]]:
    out = []
    for path, route in _flatten(p.routes):
        if isinstance(route, APIRoute) and path.startswith(("/api/v1", "/viser")):
            for method in sorted((route.methods or set()) - {"HEAD"}):
                out.append((method, path))
    return out


def test_route_table_includes_the_websocket(protected: Protected) -> None:
    ws = [path for path, r in _flatten(protected.routes) if isinstance(r, APIWebSocketRoute)]
    assert "/viser/{dataset_id}" in ws, ws


def _request(p: Protected, method: str, path: str, headers: dict[str, str]) -> int:
    url = path.format(**p.ids)
    if method == "DELETE":  # refused (no token) or tried on a throwaway id (with it)
        url = url.replace(p.ids["dataset_id"], "0" * 16).replace(p.ids["upload_id"], "1" * 16)
    params = {"channels": "acc_x"} if path.endswith("/window") else None
    body = {"t": 0.5} if path.endswith("/cursor") else {}
    with p.http.stream(
        method, url, headers=headers, params=params, json=body if method == "POST" else None
    ) as r:
        return r.status_code  # headers only: the event streams are closed at once


def test_every_route_requires_the_token(protected: Protected) -> None:
    routes = _http_routes(protected)
    assert len(routes) >= 15, routes
    refused, accepted = {}, {}
    for method, path in routes:
        refused[(method, path)] = _request(protected, method, path, {})
        accepted[(method, path)] = _request(protected, method, path, AUTH)
        wrong = _request(protected, method, path, {"Authorization": "Bearer wrong"})
        if (method, path) not in OPEN_ROUTES:
            assert wrong in (401, 403), (method, path, wrong)
    bad = {k: v for k, v in refused.items() if k not in OPEN_ROUTES and v not in (401, 403)}
    assert not bad, f"answered without the token: {bad}"
    bad = {k: v for k, v in accepted.items() if v in (401, 403) or v >= 500}
    assert not bad, f"refused or failed with the token: {bad}"
    assert refused[("GET", "/api/v1/health")] == 200  # the documented exception


def test_token_as_query_parameter(protected: Protected) -> None:
    """``?token=`` counts on links and event streams (a browser sets no header there), not on
    the JSON routes, where it would only land in access logs."""
    run = protected.ids["run_id"]
    url = f"{protected.base}/api/v1/runs/{run}/export.csv"
    assert httpx.get(url, params={"token": TOKEN}).status_code == 200
    assert httpx.get(url, params={"token": TOKEN + "x"}).status_code == 401
    url = f"{protected.base}/api/v1/datasets"
    refused = httpx.get(url, params={"token": TOKEN})
    assert refused.status_code == 401 and "Authorization" in refused.json()["detail"]


def _ws_status(p: Protected, query: str, headers: dict[str, str]) -> int:
    """101 when the viser websocket relay accepts the handshake, else the HTTP status."""
    host = p.base.removeprefix("http://")
    url = f"ws://{host}/viser/{p.ids['dataset_id']}{query}"

    async def attempt() -> int:
        try:
            async with websockets.asyncio.client.connect(
                url,
                additional_headers=headers,
                origin=websockets.Origin(p.base),
                open_timeout=20,
            ):
                return 101
        except websockets.exceptions.InvalidStatus as exc:
            return int(exc.response.status_code)

    return asyncio.run(attempt())


def test_viser_websocket_requires_the_token(protected: Protected) -> None:
    assert _ws_status(protected, "", {}) in (401, 403)
    assert _ws_status(protected, "?token=wrong", {}) in (401, 403)
    assert _ws_status(protected, f"?token={TOKEN}", {}) == 101
    assert _ws_status(protected, "", AUTH) == 101


def test_dataset_ids_are_random(protected: Protected) -> None:
    ids = set()
    with httpx.Client(base_url=protected.base, timeout=30, headers=AUTH) as c:
        for _ in range(3):
            r = c.post("/api/v1/datasets", files={"file": ("x.csv", kit.log_csv(200), "t/csv")})
            ids.add(r.json()["dataset"]["id"])
    assert len(ids) == 3
    assert all(len(i) == 16 and int(i, 16) >= 0 for i in ids)


# ---------------------------------------------------------------- ids and path traversal

EVIL_IDS = [  # (a literal ".." is resolved by the client before it is sent)
    "%2e%2e",
    "..%2f..%2fetc%2fpasswd",
    "%2e%2e%2f%2e%2e%2foutside",
    "..%5c..%5coutside",
    "outside",
    "a" * 5000,
    "%00",
    "0123456789abcdef%00",
    "0123456789ABCDEF",
    "%20",
]


@pytest.fixture()
def audited(tmp_path: Path) -> Iterator[tuple[TestClient, Path, list[str]]]:
    """A client, the data dir, and the paths Python opened while a flag is up."""
    outside = tmp_path / "outside.parquet"
    outside.write_bytes(b"PAR1 secret PAR1")
    (tmp_path / "outside").write_text("secret")
    opened: list[str] = []
    recording = threading.Event()

    def hook(event: str, args: tuple[Any, ...]) -> None:
        if recording.is_set() and event in ("open", "os.remove", "os.rename", "os.listdir"):
            opened.append(str(args[0]) if args else "")

    sys.addaudithook(hook)  # audit hooks cannot be removed: gated by the event
    settings = Settings(data_dir=tmp_path / "data", demo=False)
    with TestClient(
        create_app(settings), raise_server_exceptions=False, base_url="http://127.0.0.1"
    ) as client:
        recording.set()
        try:
            yield client, tmp_path / "data", opened
        finally:
            recording.clear()


@pytest.mark.parametrize("evil", EVIL_IDS, ids=range(len(EVIL_IDS)))
def test_ids_never_reach_outside(audited: tuple[TestClient, Path, list[str]], evil: str) -> None:
    client, data_dir, opened = audited
    outside = data_dir.parent
    for method, path in [
        ("GET", "/api/v1/datasets/{}"),
        ("DELETE", "/api/v1/datasets/{}"),
        ("GET", "/api/v1/datasets/{}/allan"),
        ("GET", "/api/v1/datasets/{}/window?channels=acc_x"),
        ("POST", "/api/v1/datasets/{}/filter"),
        ("GET", "/api/v1/runs/{}"),
        ("GET", "/api/v1/runs/{}/export.csv"),
        ("GET", "/api/v1/jobs/{}"),
        ("GET", "/api/v1/uploads/{}"),
        ("DELETE", "/api/v1/uploads/{}"),
        ("POST", "/api/v1/uploads/{}/confirm"),
        ("GET", "/viser/{}/"),
    ]:
        r = client.request(method, path.format(evil), json={} if method == "POST" else None)
        assert r.status_code in (404, 405, 422), (method, path, evil, r.status_code, r.text)
        assert "secret" not in r.text
    assert (outside / "outside.parquet").exists() and (outside / "outside").exists()
    data = data_dir.resolve()
    strays = [
        p
        for p in opened
        if p
        and Path(p).is_absolute()
        and str(Path(p).resolve()).startswith(str(outside))
        and not str(Path(p).resolve()).startswith(str(data))
    ]
    assert not strays, strays


# ---------------------------------------------------------------- limits


def test_upload_and_sample_limits(tmp_path: Path) -> None:
    settings = Settings(
        data_dir=tmp_path / "d", demo=False, max_upload_bytes=50_000, max_samples=500
    )
    with TestClient(
        create_app(settings), raise_server_exceptions=False, base_url="http://127.0.0.1"
    ) as c:
        big = kit.log_csv(1200)  # ~ 80 kB
        assert len(big) > 50_000
        r = c.post("/api/v1/datasets", files={"file": ("big.csv", big, "text/csv")})
        assert r.status_code == 413 and "limit" in r.json()["detail"], r.text
        r = c.post("/api/v1/datasets", content=big, params={"filename": "big.csv"})
        assert r.status_code == 413, r.text
        rows = kit.log_csv(600)  # under the byte limit, over the sample limit
        assert len(rows) < 50_000
        r = c.post("/api/v1/datasets", files={"file": ("rows.csv", rows, "text/csv")})
        assert r.status_code == 413 and "500" in r.json()["detail"], r.text
        ok = c.post("/api/v1/datasets", files={"file": ("ok.csv", kit.log_csv(400), "t/csv")})
        assert ok.status_code == 201, ok.text
        assert [d["n"] for d in c.get("/api/v1/datasets").json()["datasets"]] == [400]


def test_concurrent_job_limit(tmp_path: Path) -> None:
    """max_concurrent_jobs = 1: three filter jobs never run two at a time, and all finish."""
    settings = Settings(
        data_dir=tmp_path / "d", demo=False, max_concurrent_jobs=1, job_threshold_samples=1000
    )
    with TestClient(
        create_app(settings), raise_server_exceptions=False, base_url="http://127.0.0.1"
    ) as c:
        r = c.post("/api/v1/datasets", files={"file": ("l.csv", kit.log_csv(60_000), "t/csv")})
        dataset_id = r.json()["dataset"]["id"]
        jobs = []
        for _ in range(3):
            r = c.post(f"/api/v1/datasets/{dataset_id}/filter", json={})
            assert r.status_code == 202, r.text
            jobs.append(r.json()["job_id"])
        # One query of the catalog's jobs table is a consistent snapshot (the worker persists
        # "done" before it starts the next job); three GETs in turn are not.
        catalog = sqlite3.connect(f"file:{tmp_path / 'd' / 'catalog.sqlite3'}?mode=ro", uri=True)
        most, waited = 0, False  # most running at once; a job seen queued behind a running one
        deadline = time.monotonic() + 90
        while True:
            rows = dict(catalog.execute("SELECT id, status FROM jobs").fetchall())
            states = [rows.get(j, "missing") for j in jobs]
            running = states.count("running")
            most = max(most, running)
            waited = waited or (running == 1 and "queued" in states)
            if all(s in ("done", "failed", "cancelled") for s in states):
                break
            assert time.monotonic() < deadline, states
            time.sleep(0.02)
        catalog.close()
        assert states == ["done"] * 3, states
        assert [c.get(f"/api/v1/jobs/{j}").json()["status"] for j in jobs] == ["done"] * 3
        assert most == 1, f"{most} jobs ran at once with max_concurrent_jobs = 1"
        assert waited, "no job was ever seen waiting for the one worker"


# ---------------------------------------------------------------- CORS


@pytest.mark.parametrize("origins", [(), ("http://dashboard.example",)])
def test_cors_closed_to_foreign_origins(tmp_path: Path, origins: tuple[str, ...]) -> None:
    settings = Settings(data_dir=tmp_path / "d", demo=False, cors_origins=origins)
    evil = {"Origin": "http://evil.example"}
    with TestClient(
        create_app(settings), raise_server_exceptions=False, base_url="http://127.0.0.1"
    ) as c:
        r = c.get("/api/v1/datasets", headers=evil)
        assert "access-control-allow-origin" not in r.headers
        pre = c.options(
            "/api/v1/datasets",
            headers={**evil, "Access-Control-Request-Method": "POST"},
        )
        assert "access-control-allow-origin" not in pre.headers
        if origins:  # the configured origin is allowed: the check above can fail
            ok = c.get("/api/v1/datasets", headers={"Origin": origins[0]})
            assert ok.headers.get("access-control-allow-origin") == origins[0]


# ---------------------------------------------------------------- CSV formula injection

FORMULAS = ["=cmd|' /C calc'!A0", "+SUM(1+1)", "-2+3", "@SUM(A1)", '=HYPERLINK("x")']


def _formula_cells(text: str) -> list[str]:
    """Cells (as a spreadsheet splits them) that would be evaluated as a formula."""
    bad = []
    for row in csv.reader(io.StringIO(text)):
        for cell in row:
            c = cell.lstrip(" ")
            if c[:1] in ("=", "+", "-", "@", "\t", "\r"):
                try:
                    float(c)
                except ValueError:
                    bad.append(cell)
    return bad


def test_export_cannot_start_a_formula(client_plain: TestClient) -> None:
    c = client_plain
    cols = ["t", "=cmd|' /C calc'!A0", "+1+1", "@A1", "gyr_x", "gyr_y", "gyr_z"]
    text = kit.log_csv(300).decode().splitlines()
    text[0] = ",".join(f'"{h}"' if "," in h or '"' in h else h for h in cols)
    mapping = {
        "t": "t",
        "acc_x": cols[1],
        "acc_y": cols[2],
        "acc_z": cols[3],
        "gyr_x": "gyr_x",
        "gyr_y": "gyr_y",
        "gyr_z": "gyr_z",
    }
    name = "log,=cmd|' /C calc'!A0,+1+1,@SUM(A1),-x" + ",".join(FORMULAS)
    r = c.post(
        "/api/v1/datasets",
        files={"file": ("=cmd|' -x,+y.csv", "\n".join(text).encode() + b"\n", "text/csv")},
        data={"mapping": json.dumps(mapping), "name": name},
    )
    assert r.status_code == 201, r.text
    dataset_id = r.json()["dataset"]["id"]
    r = c.post(f"/api/v1/datasets/{dataset_id}/filter", json={})
    assert r.status_code == 201, r.text
    export = c.get(f"/api/v1/runs/{r.json()['run_id']}/export.csv")
    assert export.status_code == 200, export.text
    body = export.text
    assert "cmd|" in body or "cmd_" in body  # the name is there, neutralized, not dropped
    assert any(line.lstrip().startswith("-") for line in body.splitlines()) or "-0." in body
    bad = _formula_cells(body)
    assert not bad, f"cells a spreadsheet would run: {bad[:5]}"
    cd = export.headers.get("content-disposition", "")
    assert "=" not in cd.split("filename=")[-1].strip('"')[:1]


def test_formula_detector_can_fail() -> None:
    assert _formula_cells("# a,=cmd|x\n1,-2.5,+3\n") == ["=cmd|x"]
    assert _formula_cells('"@SUM(A1)",x\n') == ["@SUM(A1)"]


@pytest.fixture()
def client_plain(tmp_path: Path) -> Iterator[TestClient]:
    settings = Settings(data_dir=tmp_path / "d", demo=False)
    with TestClient(
        create_app(settings), raise_server_exceptions=False, base_url="http://127.0.0.1"
    ) as c:
        yield c
