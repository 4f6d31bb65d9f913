"""Upload, preview/confirm, list, metadata, delete, Allan and the errors a user can cause."""

from __future__ import annotations

import gzip
import json
from pathlib import Path

import numpy as np
import pytest
from apidata import imu_csv, make_client, random_walk_csv, upload
from fastapi.testclient import TestClient


def test_health_docs_and_page(client: TestClient) -> None:
    health = client.get("/api/v1/health")
    assert health.status_code == 200 and health.json()["status"] == "ok"
    assert client.get("/docs").status_code == 200
    paths = client.get("/openapi.json").json()["paths"]
    for p in (
        "/api/v1/datasets",
        "/api/v1/datasets/{dataset_id}",
        "/api/v1/datasets/{dataset_id}/allan",
        "/api/v1/datasets/{dataset_id}/filter",
        "/api/v1/datasets/{dataset_id}/window",
        "/api/v1/runs/{run_id}",
        "/api/v1/runs/{run_id}/export.csv",
        "/api/v1/jobs/{job_id}/events",
    ):
        assert p in paths, p
    page = client.get("/").text
    for testid in (
        "upload-input",
        "dataset-list",
        "allan-plot",
        "noise-table",
        "signal-plot",
        "tuning-panel",
        "attitude-plot",
        "attitude-3d",
        "download-csv",
        "status",
    ):
        assert f'data-testid="{testid}"' in page, testid
    assert "cdn" not in page.lower()
    js = client.get("/vendor/plotly.min.js")
    assert js.status_code == 200 and len(js.content) > 1_000_000
    assert client.get("/static/main.js").status_code == 200


def test_upload_multipart_then_list_get_delete(client: TestClient, small_csv: bytes) -> None:
    body = upload(client, small_csv, "walk.csv")
    meta = body["dataset"]
    assert meta["n"] == 4000 and meta["rate"] == pytest.approx(100.0, rel=1e-9)
    assert meta["duration"] == pytest.approx(39.99, rel=1e-9)
    assert meta["channels"][:3] == ["acc_x", "acc_y", "acc_z"] and meta["has_reference"]
    assert meta["mapping"]["gyr_z"] == "gyr_z"
    assert body["preview"]["columns"][:2] == ["t", "acc_x"]
    listed = client.get("/api/v1/datasets").json()["datasets"]
    assert [d["id"] for d in listed] == [meta["id"]]
    got = client.get(f"/api/v1/datasets/{meta['id']}").json()
    assert got["units"]["gyr"] == "rad/s" and got["runs"] == []
    assert client.delete(f"/api/v1/datasets/{meta['id']}").status_code == 204
    gone = client.get(f"/api/v1/datasets/{meta['id']}")
    assert gone.status_code == 404 and "no dataset" in gone.json()["detail"]


def test_raw_body_upload_with_units_in_header(client: TestClient) -> None:
    # x-io Fusion style header: deg/s and g, converted to rad/s and m/s^2 by the loader
    rng = np.random.default_rng(3)
    n = 500
    t = np.arange(n) / 100.0
    gyr_dps = rng.normal(0.0, 0.5, (n, 3))
    acc_g = np.column_stack([np.zeros(n), np.zeros(n), np.ones(n)]) + rng.normal(0, 1e-3, (n, 3))
    header = (
        "Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),"
        "Accelerometer X (g),Accelerometer Y (g),Accelerometer Z (g)"
    )
    rows = "\n".join(",".join(f"{v:.9g}" for v in r) for r in np.column_stack([t, gyr_dps, acc_g]))
    data = gzip.compress(f"{header}\n{rows}\n".encode())
    r = client.post("/api/v1/datasets", params={"filename": "fusion.csv.gz"}, content=data)
    assert r.status_code == 201, r.text
    meta = r.json()["dataset"]
    assert meta["units"]["gyr"] == "deg/s" and meta["units"]["acc"] == "g"
    win = client.get(
        f"/api/v1/datasets/{meta['id']}/window",
        params={"channels": "gyr_x,acc_z", "points": 20000},
    ).json()
    # the window endpoint sends ~6 significant digits of the series' peak (compact JSON)
    gyr_x = np.radians(gyr_dps[:, 0])
    np.testing.assert_allclose(
        win["channels"]["gyr_x"]["raw"]["y"], gyr_x, rtol=0, atol=1e-5 * np.abs(gyr_x).max()
    )
    np.testing.assert_allclose(
        win["channels"]["acc_z"]["raw"]["y"], 9.80665 * acc_g[:, 2], rtol=0, atol=1e-5 * 9.81
    )


def test_dry_run_then_confirm_with_an_explicit_mapping(client: TestClient) -> None:
    n = 300
    t_ms = np.arange(n) * 10.0
    table = np.column_stack([t_ms, np.full(n, 0.1), np.full(n, 0.2), np.full(n, 1.0)])
    table = table + np.random.default_rng(0).normal(0, 1e-3, table.shape) * [0, 1, 1, 1]
    text = "stamp,first,second,third\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in table)
    bad = client.post(
        "/api/v1/datasets", params={"filename": "odd.csv", "dry_run": 1}, content=text.encode()
    )
    assert bad.status_code == 400 and "no accelerometer" in bad.json()["detail"]
    mapping = {
        "t": "stamp",
        "acc_x": "first",
        "acc_y": "second",
        "acc_z": "third",
        "units": {"t": "ms", "acc": "g"},
    }
    pre = client.post(
        "/api/v1/datasets",
        params={"filename": "odd.csv", "dry_run": 1, "mapping": json.dumps(mapping)},
        content=text.encode(),
    )
    assert pre.status_code == 200, pre.text
    body = pre.json()
    assert body["preview"]["columns"] == ["stamp", "first", "second", "third"]
    assert body["preview"]["rate"] == pytest.approx(100.0)
    assert client.get("/api/v1/datasets").json()["datasets"] == []  # nothing stored yet
    again = client.get(f"/api/v1/uploads/{body['upload_id']}")
    assert again.status_code == 400  # without the mapping the columns are still unknown
    ok = client.post(f"/api/v1/uploads/{body['upload_id']}/confirm", json={"mapping": mapping})
    assert ok.status_code == 201, ok.text
    meta = ok.json()["dataset"]
    assert meta["mapping_explicit"] and meta["units"]["acc"] == "g"
    win = client.get(
        f"/api/v1/datasets/{meta['id']}/window", params={"channels": "acc_z", "points": 1000}
    ).json()
    assert np.mean(win["channels"]["acc_z"]["raw"]["y"]) == pytest.approx(9.80665, rel=1e-3)
    assert client.delete(f"/api/v1/uploads/{body['upload_id']}").status_code == 204
    assert client.get(f"/api/v1/uploads/{body['upload_id']}").status_code == 404


BAD_UPLOADS = [
    ("empty", "empty.csv", b"", 400, "empty"),
    ("binary", "photo.csv", bytes(range(256)) * 40, 400, ""),
    ("no columns", "x.csv", b"foo,bar,baz\n1,2,3\n4,5,6\n" * 20, 400, "no accelerometer"),
    ("fake gzip", "log.csv.gz", b"t,acc_x,acc_y,acc_z\n0,1,2,3\n", 400, "not gzip"),
    ("broken gzip", "log.csv.gz", b"\x1f\x8b\x08\x00garbage-not-deflate" * 10, 400, "gzip"),
    (
        "text in a sensor column",
        "t.csv",
        b"t,acc_x,acc_y,acc_z\n" + b"0,1,2,3\n" * 5 + b"0.5,hello,2,3\n" + b"1,1,2,3\n" * 20,
        400,
        "",
    ),
]


@pytest.mark.parametrize(
    "name,filename,data,code,word", BAD_UPLOADS, ids=[b[0] for b in BAD_UPLOADS]
)
def test_bad_uploads_get_a_4xx_json_detail(
    client: TestClient, name: str, filename: str, data: bytes, code: int, word: str
) -> None:
    for how in ("multipart", "raw"):
        if how == "multipart":
            r = client.post("/api/v1/datasets", files={"file": (filename, data, "text/csv")})
        else:
            r = client.post("/api/v1/datasets", params={"filename": filename}, content=data)
        assert r.status_code == code, (how, r.text)
        detail = r.json()["detail"]
        assert isinstance(detail, str) and 0 < len(detail) < 400
        assert word.lower() in detail.lower()
    assert client.get("/api/v1/health").status_code == 200
    assert client.get("/api/v1/datasets").json()["datasets"] == []


def test_upload_over_the_size_limit_is_refused_while_streaming(tmp_path: Path) -> None:
    data = imu_csv(n=3000)
    with make_client(tmp_path / "d", max_upload_bytes=50_000) as c:

        def chunks():  # no Content-Length: the limit must hold while streaming
            for i in range(0, len(data), 8192):
                yield data[i : i + 8192]

        r = c.post("/api/v1/datasets", params={"filename": "big.csv"}, content=chunks())
        assert r.status_code == 413 and "limit" in r.json()["detail"]
        assert "--max-upload-mb" in r.json()["detail"]
        r = c.post("/api/v1/datasets", files={"file": ("big.csv", data, "text/csv")})
        assert r.status_code == 413
        assert not list((tmp_path / "d" / "tmp").iterdir())  # no half-written file is left
        assert c.get("/api/v1/datasets").json()["datasets"] == []
        assert (
            c.post(
                "/api/v1/datasets", params={"filename": "ok.csv"}, content=imu_csv(n=300)
            ).status_code
            == 201
        )


def test_sample_limit(tmp_path: Path) -> None:
    with make_client(tmp_path / "d", max_samples=1000) as c:
        r = c.post("/api/v1/datasets", params={"filename": "a.csv"}, content=imu_csv(n=2000))
        assert r.status_code == 413
        detail = r.json()["detail"]
        assert "2000 rows, more than the limit of 1000" in detail
        # what to do about it: the server's setting, or the CLI that streams the Allan deviation
        assert "--max-samples" in detail and "IMULAB_MAX_SAMPLES" in detail
        assert "imulab allan FILE" in detail
        # a text longer than the sample limit allows (512 bytes a sample) stops at its bytes,
        # and says the same
        r = c.post("/api/v1/datasets", params={"filename": "b.csv"}, content=imu_csv(n=6000))
        assert r.status_code == 413
        detail = r.json()["detail"]
        assert "b.csv: decompresses to more than 577536 bytes" in detail
        assert "--max-samples" in detail and "512 bytes a sample" in detail
        assert c.get("/api/v1/datasets").json()["datasets"] == []


def test_ids_are_validated(client: TestClient) -> None:
    for bad in ("..%2F..%2Fcatalog", "DEMO", "0123", "zzzzzzzzzzzzzzzz"):
        r = client.get(f"/api/v1/datasets/{bad}")
        assert r.status_code == 404, bad
        assert "detail" in r.json()
    assert client.get("/api/v1/runs/..").status_code == 404
    assert client.get("/api/v1/jobs/abc/events").status_code == 404


def test_allan_values_and_cache(client: TestClient, small_csv: bytes) -> None:
    ds = upload(client, small_csv)["dataset"]["id"]
    first = client.get(f"/api/v1/datasets/{ds}/allan")
    assert first.status_code == 200
    allan = first.json()
    acc = allan["sensors"]["acc"]
    assert set(allan["sensors"]) == {"acc", "gyr", "mag"}
    assert len(acc["adev"]) == 3 and len(acc["adev"][0]) == len(acc["tau"])
    assert acc["tau"][0] == pytest.approx(0.01, rel=1e-9)
    # the generator's white noise: sigma 0.02 m/s^2 per sample at 100 Hz -> N = 0.002
    np.testing.assert_allclose(acc["params"]["white"], 0.002, rtol=0.1)
    np.testing.assert_allclose(acc["params"]["white_discrete"], 0.02, rtol=0.1)
    for lo, mid, hi in zip(acc["lo"][0], acc["adev"][0], acc["hi"][0], strict=True):
        assert lo <= mid <= hi
    # the white-noise model line passes through N / sqrt(tau)
    np.testing.assert_allclose(
        acc["model"]["white"][0],
        np.array(acc["params"]["white"][0]) / np.sqrt(acc["tau"]),
        rtol=1e-12,
    )
    gyr_rows = {(r["symbol"], r["unit"]): r["values"] for r in allan["sensors"]["gyr"]["table"]}
    arw = gyr_rows[("ARW", "deg/sqrt(h)")]
    n_gyr = allan["sensors"]["gyr"]["params"]["white"]
    np.testing.assert_allclose(arw[0], n_gyr[0] * 180 / np.pi * 60, rtol=1e-12)
    assert client.get(f"/api/v1/datasets/{ds}/allan").json() == allan  # cached, identical


def test_kalibr_yaml(client: TestClient) -> None:
    ds = upload(client, random_walk_csv())["dataset"]["id"]
    r = client.get(f"/api/v1/datasets/{ds}/allan/kalibr.yaml")
    assert r.status_code == 200, r.text
    assert "attachment" in r.headers["content-disposition"]
    values = {}
    for line in r.text.splitlines():
        if ":" in line and not line.startswith("#"):
            key, rest = line.split(":", 1)
            try:
                values[key.strip()] = float(rest.split("#")[0])
            except ValueError:
                continue
    assert values["update_rate"] == pytest.approx(100.0)
    assert values["accelerometer_noise_density"] == pytest.approx(0.002, rel=0.15)
    assert values["gyroscope_noise_density"] == pytest.approx(2e-4, rel=0.15)
    assert values["accelerometer_random_walk"] == pytest.approx(1e-3, rel=0.5)


def test_kalibr_missing_gyro_is_a_clear_400(client: TestClient) -> None:
    text = b"t,acc_x,acc_y,acc_z\n" + b"".join(
        f"{i / 100},{np.sin(i)},0.1,9.8\n".encode() for i in range(400)
    )
    ds = upload(client, text)["dataset"]["id"]
    r = client.get(f"/api/v1/datasets/{ds}/allan/kalibr.yaml")
    assert r.status_code == 400 and "Kalibr" in r.json()["detail"]


def test_token_guards_every_api_route(tmp_path: Path, small_csv: bytes) -> None:
    with make_client(tmp_path / "d", token="s3cret") as c:
        assert c.get("/api/v1/health").status_code == 200  # open for container health checks
        assert c.get("/api/v1/datasets").status_code == 401
        assert (
            c.post("/api/v1/datasets", params={"filename": "a.csv"}, content=small_csv).status_code
            == 401
        )
        ok = c.get("/api/v1/datasets", headers={"Authorization": "Bearer s3cret"})
        assert ok.status_code == 200
        # ?token= counts only where a browser cannot send a header (links, event streams)
        assert c.get("/api/v1/datasets", params={"token": "s3cret"}).status_code == 401
        assert c.get("/api/v1/datasets", params={"token": "wrong"}).status_code == 401
        assert c.get("/").status_code == 200  # the page itself carries no data


def test_cors_closed_by_default(client: TestClient) -> None:
    r = client.get("/api/v1/health", headers={"Origin": "http://evil.example"})
    assert "access-control-allow-origin" not in r.headers
