"""Every case of the bad-input corpus through the HTTP API, then the server's state afterwards.

A case expected "reject" gets a 4xx with a JSON ``{"detail": "..."}`` naming the problem (never a
500); "accept" gets 201 and a dataset. After the whole corpus (uploaded as multipart and as a raw
body) the server still answers, a dataset stored before it is unchanged (metadata and the bytes of
its file on disk), and the catalog lists exactly the accepted uploads, with no file on disk that
the catalog does not name. A 2 GB stream beyond the limit is refused with 413 after reading about
the limit.
"""

from __future__ import annotations

import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).parent))
import corpus  # noqa: E402
import kit  # noqa: E402

from imulab.app import create_app  # noqa: E402
from imulab.service.settings import Settings  # noqa: E402
from imulab.service.store import ID_RE  # noqa: E402

CASES = corpus.cases()
MODES = ("multipart", "raw")
UPLOAD_LIMIT = 4 << 20  # bytes: every corpus file fits (the 2 MB line reaches the loader)
SAMPLE_LIMIT = 20_000  # rows: the gzip bomb (64 MiB of text) is far beyond what they can hold

# (mode, case name) -> the answer; filled by test_case, completed by test_state_after_corpus
RESULTS: dict[tuple[str, str], tuple[int, dict[str, Any]]] = {}


class Server:
    def __init__(self, client: TestClient, data_dir: Path) -> None:
        self.client = client
        self.data_dir = data_dir
        self.sentinel: dict[str, Any] = {}
        self.sentinel_hash = ""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    data_dir = tmp_path_factory.mktemp("bad-inputs") / "data"
    settings = Settings(
        data_dir=data_dir, demo=False, max_upload_bytes=UPLOAD_LIMIT, max_samples=SAMPLE_LIMIT
    )
    with TestClient(
        create_app(settings), raise_server_exceptions=False, base_url="http://127.0.0.1"
    ) as client:
        srv = Server(client, data_dir)
        r = client.post(
            "/api/v1/datasets", files={"file": ("before.csv", kit.log_csv(), "text/csv")}
        )
        assert r.status_code == 201, r.text
        srv.sentinel = client.get(f"/api/v1/datasets/{r.json()['dataset']['id']}").json()
        srv.sentinel_hash = _dataset_file_hash(srv)
        yield srv


def _dataset_file_hash(srv: Server) -> str:
    hashes = kit.tree_hashes(srv.data_dir / "datasets")
    return hashes[f"{srv.sentinel['id']}.parquet"]


def _post(client: TestClient, case: corpus.Case, mode: str) -> httpx.Response:
    if mode == "multipart":
        return client.post(
            "/api/v1/datasets", files={"file": (case.filename, case.data, "text/csv")}
        )
    return client.post(
        "/api/v1/datasets",
        params={"filename": case.filename},
        content=case.data,
        headers={"Content-Type": "application/octet-stream"},
    )


def _run(srv: Server, case: corpus.Case, mode: str) -> tuple[int, dict[str, Any]]:
    r = _post(srv.client, case, mode)
    try:
        body = r.json()
    except ValueError:
        body = {"_text": r.text[:300]}
    RESULTS[(mode, case.name)] = (r.status_code, body)
    return r.status_code, body


@pytest.mark.parametrize("mode", MODES)
@pytest.mark.parametrize("case", CASES, ids=[c.name for c in CASES])
def test_case(server: Server, case: corpus.Case, mode: str) -> None:
    status, body = _run(server, case, mode)
    assert status != 500 and status < 500, f"{status}: {body}"
    if case.expected == "accept":
        assert status == 201, f"{status}: {body}"
        meta = body["dataset"]
        assert ID_RE.match(meta["id"]), meta["id"]
        assert meta["n"] >= 10
        got = server.client.get(f"/api/v1/datasets/{meta['id']}")
        assert got.status_code == 200 and got.json()["n"] == meta["n"]
        return
    assert 400 <= status < 500, f"{status}: {body}"
    assert set(body) == {"detail"}, body
    detail = body["detail"]
    assert isinstance(detail, str) and detail.strip(), body
    assert "\n" not in detail and len(detail) < 500, detail
    assert "internal error" not in detail.lower() and "Traceback" not in detail, detail
    for word in case.words:
        assert word.lower() in detail.lower(), detail
    for word in (*case.forbid, *corpus.INTERNALS):
        assert word.lower() not in detail.lower(), detail
    if case.name == "gzip-bomb":  # refused by the decompressed-size limit, not parsed
        assert status == 413 and "limit" in detail, detail


def test_state_after_corpus(server: Server) -> None:
    """The server still serves, the earlier dataset is untouched, no half dataset is visible."""
    for mode in MODES:
        for case in CASES:
            if (mode, case.name) not in RESULTS:  # when run alone (-k): upload it here
                _run(server, case, mode)
    client = server.client
    assert client.get("/api/v1/health").json()["status"] == "ok"
    now = client.get(f"/api/v1/datasets/{server.sentinel['id']}")
    assert now.status_code == 200
    assert now.json() == server.sentinel
    assert _dataset_file_hash(server) == server.sentinel_hash
    accepted = {
        body["dataset"]["id"]
        for status, body in RESULTS.values()
        if status == 201 and "dataset" in body
    }
    listed = {d["id"] for d in client.get("/api/v1/datasets").json()["datasets"]}
    assert listed == accepted | {server.sentinel["id"]}
    on_disk = set(kit.tree_hashes(server.data_dir / "datasets"))
    assert on_disk == {f"{i}.parquet" for i in listed}, on_disk ^ {f"{i}.parquet" for i in listed}
    assert not list((server.data_dir / "tmp").iterdir()), "upload parts left in tmp/"
    assert not list((server.data_dir / "uploads").iterdir()), "uploads kept without dry_run"
    # every stored dataset is readable as a dataset (a window of its first channel)
    for dataset_id in listed:
        r = client.get(
            f"/api/v1/datasets/{dataset_id}/window", params={"channels": "acc_x", "points": 50}
        )
        assert r.status_code == 200, r.text


class Counting:
    """A body of ``total`` bytes in ``chunk``-byte pieces that counts what it handed out."""

    def __init__(self, total: int, chunk: int = 64 << 10, prefix: bytes = b"") -> None:
        self.total, self.chunk, self.prefix = total, chunk, prefix
        self.sent = 0

    def __iter__(self) -> Iterator[bytes]:
        piece = b"0," * (self.chunk // 2)
        if self.prefix:
            self.sent += len(self.prefix)
            yield self.prefix
        while self.sent < self.total:
            self.sent += len(piece)
            yield piece


TWO_GB = 2 << 30
STREAM_LIMIT = 4 << 20
SLACK = 24 << 20  # what loopback socket buffers (client send + server receive) can hold


@pytest.fixture(scope="module")
def live(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    data_dir = tmp_path_factory.mktemp("stream") / "data"
    settings = Settings(data_dir=data_dir, demo=False, max_upload_bytes=STREAM_LIMIT)
    with kit.uvicorn_thread(settings) as base:
        yield base


@pytest.mark.parametrize("how", ["raw-chunked", "multipart-chunked", "declared-2GB"])
def test_two_gb_stream_refused(live: str, how: str) -> None:
    """413 after reading about the limit, with the length absent (chunked) or declared."""
    boundary = "imulabboundary"
    headers = {"Content-Type": "application/octet-stream"}
    prefix = b""
    if how.startswith("multipart"):
        headers = {"Content-Type": f"multipart/form-data; boundary={boundary}"}
        prefix = (
            f'--{boundary}\r\nContent-Disposition: form-data; name="file"; filename="big.csv"\r\n'
            "Content-Type: text/csv\r\n\r\n"
        ).encode()
    if how == "declared-2GB":
        headers["Content-Length"] = str(TWO_GB)
    body = Counting(TWO_GB, prefix=prefix)
    with httpx.Client(timeout=60.0) as c:
        r = c.post(f"{live}/api/v1/datasets?filename=big.csv", content=iter(body), headers=headers)
    assert body.sent < STREAM_LIMIT + SLACK, f"the client handed out {body.sent} bytes"
    assert r.status_code == 413, r.text
    assert "limit" in r.json()["detail"]
    _still_serving_and_empty(live)


def test_lying_content_length(live: str) -> None:
    """A Content-Length of 1000 followed by 2 GB: the server reads the declared 1000 bytes (not
    a log: 400), treats the rest as a malformed next request and closes the connection."""
    host, port = live.removeprefix("http://").split(":")
    head = (
        f"POST /api/v1/datasets?filename=lie.csv HTTP/1.1\r\nHost: {host}:{port}\r\n"
        "Content-Type: application/octet-stream\r\nContent-Length: 1000\r\n\r\n"
    ).encode()
    piece = b"0," * (32 << 10)
    sent = 0
    reply = b""
    with socket.create_connection((host, int(port)), timeout=20.0) as sock:
        sock.sendall(head)
        try:
            while sent < TWO_GB:
                sock.sendall(piece)
                sent += len(piece)
        except (BrokenPipeError, ConnectionResetError):
            pass
        try:
            while chunk := sock.recv(65536):
                reply += chunk
        except (ConnectionResetError, TimeoutError):
            pass
    assert sent < STREAM_LIMIT + SLACK, f"sent {sent} bytes before the server closed"
    if reply:  # the answer to the 1000-byte request, unless the reset discarded it
        assert reply.startswith(b"HTTP/1.1 4"), reply[:200]
    _still_serving_and_empty(live)


def _still_serving_and_empty(base: str) -> None:
    assert httpx.get(f"{base}/api/v1/health", timeout=5).status_code == 200
    assert httpx.get(f"{base}/api/v1/datasets", timeout=5).json()["datasets"] == []
