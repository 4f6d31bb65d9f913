"""The datasheet spec route, the report page and the fleet job, over HTTP.

Oracles: the unit factors in closed form (deg = pi / 180 rad, ug = 1e-6 g), the simulator's
preset figures, the API's own answers (the report must print the same numbers), and
``imulab batch``'s per-log function on the same file (the fleet job must give its rows).
"""

from __future__ import annotations

import html
import io
import json
import math
import re
import time
from html.parser import HTMLParser
from pathlib import Path
from typing import Any

import pyarrow.parquet as pq
import pytest
from apidata import imu_csv
from fastapi.testclient import TestClient

from imulab.core.units import GRAVITY
from imulab.service.batch import characterize, rows_table
from imulab.service.report import fmt
from imulab.sim.presets import PRESETS

DEG = math.pi / 180.0
# imu_csv: gyro white noise 0.002 rad/s per sample at 100 Hz -> N = 2e-4 rad/s/sqrt(Hz)
# (0.01146 deg/s/sqrt(Hz)); acc 0.02 m/s^2 per sample -> 2e-3 m/s^2/sqrt(Hz) (204 ug/sqrt(Hz))
SPEC = {
    "gyr": {"white": {"max": 0.02, "unit": "deg/s/sqrt(Hz)"}},  # passes x, y
    "acc": {"white": {"max": 100, "unit": "ug/sqrt(Hz)"}},  # fails
}


def upload(client: TestClient, data: bytes, name: str = "log.csv") -> str:
    r = client.post("/api/v1/datasets", files={"file": (name, data, "text/csv")})
    assert r.status_code == 201, r.text
    return str(r.json()["dataset"]["id"])


def wait_job(client: TestClient, job_id: str, timeout: float = 60.0) -> dict[str, Any]:
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        state = client.get(f"/api/v1/jobs/{job_id}").json()
        if state["status"] in ("done", "failed", "cancelled"):
            return state  # type: ignore[no-any-return]
        time.sleep(0.1)
    raise AssertionError(f"job {job_id} did not finish")


# ------------------------------------------------------------------------------------- spec


def test_spec_lists_units_and_the_presets_datasheets(client: TestClient) -> None:
    info = client.get("/api/v1/spec").json()
    assert "deg/sqrt(h)" in info["units"]["gyr"]["white"]["units"]
    assert info["units"]["acc"]["bias_instability"]["si_unit"] == "m/s^2"
    assert info["bias_floor_factor"] == pytest.approx(math.sqrt(2 * math.log(2) / math.pi))
    mpu = info["presets"]["mpu6050"]["spec"]
    sim = PRESETS["mpu6050"]
    assert mpu["gyr"]["white"]["max"] == pytest.approx(sim.gyr.white / DEG, rel=1e-3)
    assert mpu["gyr"]["bias_instability"]["max"] == pytest.approx(
        sim.gyr.bias_instability / DEG * 3600, rel=1e-3
    )
    assert mpu["acc"]["white"]["max"] == pytest.approx(sim.acc.white / (1e-6 * GRAVITY), rel=1e-3)
    assert mpu["acc"]["bias_instability"]["unit"] == "mg"
    assert "ideal" not in info["presets"]


def test_spec_check_converts_units_and_judges_each_axis(
    client: TestClient, small_csv: bytes
) -> None:
    dataset = upload(client, small_csv)
    allan = client.get(f"/api/v1/datasets/{dataset}/allan").json()
    r = client.post("/api/v1/spec/check", json={"dataset_id": dataset, "spec": SPEC})
    assert r.status_code == 200, r.text
    got = {(lim["sensor"], lim["term"]): lim for lim in r.json()["limits"]}
    gyr = got[("gyr", "white")]
    assert gyr["max_si"] == pytest.approx(0.02 * DEG, rel=1e-12)
    assert gyr["fitted_si"] == allan["sensors"]["gyr"]["params"]["white"]
    for si, shown in zip(gyr["fitted_si"], gyr["fitted"], strict=True):
        if si is not None:
            assert shown == pytest.approx(si / DEG, rel=1e-12)
    assert gyr["fitted_si"][0] == pytest.approx(2e-4, rel=0.15)  # the generated noise
    assert gyr["pass"][:2] == [True, True]
    assert gyr["line"] == {"kind": "slope-1/2", "sigma_at_1s": gyr["max_si"]}
    acc = got[("acc", "white")]
    assert acc["max_si"] == pytest.approx(100e-6 * GRAVITY, rel=1e-12)
    assert acc["pass"] == [False, False, False]
    assert r.json()["pass"] is False


@pytest.mark.parametrize(
    ("spec", "words"),
    [
        ({"gyr": {"white": {"max": 1, "unit": "furlong"}}}, "unknown unit 'furlong'"),
        ({"gyr": {"white": {"max": -1, "unit": "deg/sqrt(h)"}}}, "positive"),
        ({"baro": {"white": {"max": 1, "unit": "Pa"}}}, "unknown sensor"),
        ({"gyr": {"wobble": {"max": 1, "unit": "rad"}}}, "unknown term"),
    ],
)
def test_spec_check_names_a_bad_entry(
    client: TestClient, small_csv: bytes, spec: dict[str, Any], words: str
) -> None:
    dataset = upload(client, small_csv)
    r = client.post("/api/v1/spec/check", json={"dataset_id": dataset, "spec": spec})
    assert r.status_code == 400
    assert words in r.json()["detail"]


def test_spec_check_unknown_or_malformed_dataset_is_404(client: TestClient) -> None:
    for bad in ("0123456789abcdef", "../etc"):
        r = client.post("/api/v1/spec/check", json={"dataset_id": bad, "spec": SPEC})
        assert r.status_code == 404, r.text


# ----------------------------------------------------------------------------------- report


class _Cells(HTMLParser):
    """Text of every table cell, grouped by table (with the table's attributes)."""

    def __init__(self) -> None:
        super().__init__()
        self.tables: list[tuple[dict[str, str | None], list[list[str]]]] = []
        self._cell: list[str] | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        if tag == "table":
            self.tables.append((dict(attrs), []))
        elif tag == "tr" and self.tables:
            self.tables[-1][1].append([])
        elif tag in ("td", "th"):
            self._cell = []

    def handle_endtag(self, tag: str) -> None:
        if tag in ("td", "th") and self._cell is not None:
            self.tables[-1][1][-1].append("".join(self._cell).strip())
            self._cell = None

    def handle_data(self, data: str) -> None:
        if self._cell is not None:
            self._cell.append(data)


def _tables(page: str, cls: str) -> list[tuple[dict[str, str | None], list[list[str]]]]:
    parser = _Cells()
    parser.feed(page)
    return [t for t in parser.tables if t[0].get("class") == cls]


def test_report_numbers_equal_the_api(client: TestClient, small_csv: bytes) -> None:
    dataset = upload(client, small_csv)
    run = client.post(f"/api/v1/datasets/{dataset}/filter", json={}).json()["run"]
    allan = client.get(f"/api/v1/datasets/{dataset}/allan").json()
    check = client.post("/api/v1/spec/check", json={"dataset_id": dataset, "spec": SPEC}).json()
    r = client.get(f"/api/v1/datasets/{dataset}/report.html", params={"spec": json.dumps(SPEC)})
    assert r.status_code == 200
    assert r.headers["content-type"].startswith("text/html")
    page = r.text

    noise = _tables(page, "noise")
    assert [t[0]["data-sensor"] for t in noise] == list(allan["sensors"])
    for (_, rows), sensor in zip(noise, allan["sensors"].values(), strict=True):
        assert len(rows) == 1 + len(sensor["table"])
        for cells, row in zip(rows[1:], sensor["table"], strict=True):
            for cell, value, rel in zip(cells[2:], row["values"], row["rel"], strict=True):
                expect = fmt(value) if rel is None else f"{fmt(value)} ±{fmt(100 * rel)} %"
                assert cell == expect

    ((_, vrows),) = _tables(page, "verdicts")
    for cells, lim in zip(vrows[1:], check["limits"], strict=True):
        for cell, passed, fitted in zip(cells[2:], lim["pass"], lim["fitted"], strict=True):
            word = {True: "pass", False: "FAIL", None: "not identified"}[passed]
            assert cell == (word if passed is None else f"{word} ({fmt(fitted)})")

    ((_, frows),) = _tables(page, "filter")
    by_key = {(c[0], c[3]): c for c in frows[1:]}
    for sensor, p in run["params"].items():
        for i, axis in enumerate("xyz"):
            cells = by_key[(sensor, axis)]
            assert cells[6] == fmt(p["cutoff_hz"][i]) and cells[7] == fmt(p["lag_samples"][i])

    ((_, erows),) = _tables(page, "errors")
    errors = run["summary"]["errors"]
    for cells, key in zip(erows[1:], errors["raw"], strict=True):
        assert cells[1:] == [fmt(errors["raw"][key]), fmt(errors["filtered"][key])]
    assert html.escape(run["summary"]["verdict"]) in page
    kalibr = allan["kalibr_yaml"]
    assert html.escape(kalibr if kalibr else allan["kalibr_note"]) in page
    assert page.count("<svg") == 2  # the Allan and the attitude figures


def test_report_opens_offline(client: TestClient, small_csv: bytes) -> None:
    dataset = upload(client, small_csv)
    page = client.get(f"/api/v1/datasets/{dataset}/report.html").text
    assert "<script" not in page and "<link" not in page and "@import" not in page
    # the only URLs are XML namespace names (never fetched)
    for match in re.finditer(r"https?://[^\s\"'<>)]+", page):
        before = page[max(0, match.start() - 20) : match.start()]
        assert re.search(r"xmlns(:\w+)?=[\"']$", before), match.group(0)
    assert not re.search(r"(src|href)\s*=\s*[\"']?(https?:)?//", page)
    assert "No datasheet given" in page and "No finished filter run yet" in page


def test_report_refuses_a_bad_spec_and_a_bad_id(client: TestClient, small_csv: bytes) -> None:
    dataset = upload(client, small_csv)
    r = client.get(f"/api/v1/datasets/{dataset}/report.html", params={"spec": "{nope"})
    assert r.status_code == 400 and "not valid JSON" in r.json()["detail"]
    r = client.get("/api/v1/datasets/..%2Fx/report.html")
    assert r.status_code == 404


# ------------------------------------------------------------------------------------ fleet


def _term_rows(rows: list[dict[str, Any]]) -> dict[tuple[str, str], dict[str, Any]]:
    return {(r["sensor"], r["axis"]): r for r in rows if r["status"] == "ok"}


def test_fleet_job_gives_the_batch_rows_of_each_dataset(client: TestClient, tmp_path: Path) -> None:
    files = {seed: imu_csv(seed=seed, n=3000) for seed in (0, 1)}
    ids = {seed: upload(client, data, f"unit{seed}.csv") for seed, data in files.items()}
    r = client.post("/api/v1/fleet", json={"dataset_ids": list(ids.values()), "spec": SPEC})
    assert r.status_code == 202, r.text
    assert wait_job(client, r.json()["job_id"])["status"] == "done"
    answer = client.get(f"/api/v1/fleet/{r.json()['job_id']}").json()
    assert answer["units"] == 2 and answer["failed"] == 0
    assert {(lim["sensor"], lim["term"]) for lim in answer["limits"]} == {
        ("gyr", "white"),
        ("acc", "white"),
    }
    for seed, data in files.items():
        path = tmp_path / f"unit{seed}.csv"
        path.write_bytes(data)
        expect = _term_rows(characterize(str(path)))
        got = _term_rows([row for row in answer["rows"] if row["dataset_id"] == ids[seed]])
        assert got.keys() == expect.keys()
        for key, row in expect.items():
            for term in ("white", "bias_instability", "random_walk", "white_sigma"):
                if row[term] is None:
                    assert got[key][term] is None, (key, term)
                else:
                    assert got[key][term] == pytest.approx(row[term], rel=1e-9), (key, term)
        assert all(got[("acc", a)]["pass"] is False for a in "xyz")


def test_fleet_opens_a_results_file(client: TestClient, tmp_path: Path) -> None:
    path = tmp_path / "unit.csv"
    path.write_bytes(imu_csv(seed=3, n=3000))
    rows = characterize(str(path))
    buf = io.BytesIO()
    pq.write_table(rows_table(rows), buf)
    r = client.post(
        "/api/v1/fleet/results",
        params={"spec": json.dumps(SPEC)},
        content=buf.getvalue(),
        headers={"Content-Type": "application/octet-stream"},
    )
    assert r.status_code == 200, r.text
    got = _term_rows(r.json()["rows"])
    for key, row in _term_rows(rows).items():
        assert got[key]["white"] == row["white"]
    gyr_pass = [got[("gyr", a)]["pass_gyr_white"] for a in "xy"]
    assert gyr_pass == [True, True]


def test_fleet_refuses_bad_requests(client: TestClient, small_csv: bytes) -> None:
    r = client.post("/api/v1/fleet", json={"dataset_ids": []})
    assert r.status_code == 422
    r = client.post("/api/v1/fleet", json={"dataset_ids": ["0123456789abcdef"]})
    assert r.status_code == 404
    dataset = upload(client, small_csv)
    bad = {"gyr": {"white": {"max": 1, "unit": "furlong"}}}
    r = client.post("/api/v1/fleet", json={"dataset_ids": [dataset], "spec": bad})
    assert r.status_code == 400 and "furlong" in r.json()["detail"]
    r = client.post(
        "/api/v1/fleet/results", content=b"not parquet", headers={"Content-Type": "text/plain"}
    )
    assert r.status_code == 400 and "Parquet" in r.json()["detail"]
    assert client.get("/api/v1/fleet/0123456789abcdef").status_code == 404


def test_new_routes_require_the_token(tmp_path: Path, small_csv: bytes) -> None:
    from apidata import make_client

    with make_client(tmp_path / "d", token="s3cret") as c:
        auth = {"Authorization": "Bearer s3cret"}
        r = c.post(
            "/api/v1/datasets", files={"file": ("a.csv", small_csv, "text/csv")}, headers=auth
        )
        dataset = r.json()["dataset"]["id"]
        calls = [
            ("GET", "/api/v1/spec", None),
            ("POST", "/api/v1/spec/check", {"dataset_id": dataset, "spec": SPEC}),
            ("GET", f"/api/v1/datasets/{dataset}/report.html", None),
            ("POST", "/api/v1/fleet", {"dataset_ids": [dataset]}),
        ]
        for method, url, body in calls:
            assert c.request(method, url, json=body).status_code == 401, url
            assert c.request(method, url, json=body, params={"token": "s3cret"}).status_code == 401
            assert c.request(method, url, json=body, headers=auth).status_code in (200, 202), url
        c.cookies.set("imulab_token", "s3cret")
        page = c.get(f"/api/v1/datasets/{dataset}/report.html")
        assert page.status_code == 200  # the page's link carries the cookie
