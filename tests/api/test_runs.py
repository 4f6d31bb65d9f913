"""Filter runs, previews, jobs (SSE, cancel), the CSV export, restart persistence, sessions."""

from __future__ import annotations

import csv
import io
import json
import sqlite3
import time
from pathlib import Path

import numpy as np
import pytest
from apidata import imu_csv, make_client, upload

from imulab.core.kalman import kalman_filter
from imulab.io.loader import load


@pytest.fixture(scope="module")
def shared(tmp_path_factory: pytest.TempPathFactory):  # one app + dataset + run for read tests
    with make_client(tmp_path_factory.mktemp("runs")) as c:
        ds = upload(c, imu_csv(n=4000))["dataset"]["id"]
        r = c.post(f"/api/v1/datasets/{ds}/filter", json={"preset": "thesis"})
        assert r.status_code == 201, r.text
        yield c, ds, r.json()["run_id"]


def test_immediate_run_has_params_summary_and_verdict(shared) -> None:
    c, ds, run_id = shared
    run = c.get(f"/api/v1/runs/{run_id}").json()
    assert run["status"] == "done" and run["dataset_id"] == ds and run["progress"] == 1.0
    acc = run["params"]["acc"]
    assert acc["preset"] == "thesis" and len(acc["q"]) == 3
    # the thesis's arithmetic: lambda = q / r = 1 / sqrt(2 n_used - 1), n_used = floor(0.9 n)
    n_used = int(0.9 * 4000)
    np.testing.assert_allclose(
        np.array(acc["q"]) / np.array(acc["r"]), 1 / np.sqrt(2 * n_used - 1), rtol=1e-9
    )
    summary = run["summary"]
    assert summary["estimator"] == "imulab"
    raw, filt = summary["errors"]["raw"], summary["errors"]["filtered"]
    assert raw["total_rmse_deg"] > 0 and filt["total_rmse_deg"] > 0
    a, b = raw["total_rmse_deg"], filt["total_rmse_deg"]
    expected = "worse" if b > a * 1.02 + 0.01 else "improves" if b < a * 0.98 - 0.01 else "no real"
    assert expected in summary["verdict"]
    assert f"{a:.2f} deg -> {b:.2f} deg" in summary["verdict"]


def test_run_filtered_series_equal_the_core_filter(shared) -> None:
    c, ds, run_id = shared
    run = c.get(f"/api/v1/runs/{run_id}").json()
    win = c.get(
        f"/api/v1/datasets/{ds}/window",
        params={"channels": "acc_x,acc_y,acc_z", "points": 20000, "run": run_id},
    ).json()
    raw = np.column_stack([win["channels"][f"acc_{a}"]["raw"]["y"] for a in "xyz"])
    p = run["params"]["acc"]
    want = kalman_filter(raw, 100.0, np.array(p["q"]), np.array(p["r"]), p0=np.array(p["p0"])).x
    for i, a in enumerate("xyz"):
        got = np.array(win["channels"][f"acc_{a}"]["filtered"]["y"])
        # raw came back rounded to ~6 digits; the filter is linear with gain < 1
        np.testing.assert_allclose(got, want[:, i], rtol=0, atol=2e-4)
    assert not np.allclose(win["channels"]["acc_x"]["filtered"]["y"], raw[:, 0])


def test_window_decimates_and_keeps_the_extremes(shared) -> None:
    c, ds, run_id = shared
    full = c.get(
        f"/api/v1/datasets/{ds}/window", params={"channels": "gyr_z", "points": 20000}
    ).json()["channels"]["gyr_z"]["raw"]
    small = c.get(
        f"/api/v1/datasets/{ds}/window", params={"channels": "gyr_z", "points": 200}
    ).json()["channels"]["gyr_z"]["raw"]
    assert len(full["y"]) == 4000 and len(small["y"]) == 200
    pairs = dict(zip(full["t"], full["y"], strict=True))
    assert all(pairs[t] == y for t, y in zip(small["t"], small["y"], strict=True))  # samples
    assert small["t"][0] == full["t"][0] and small["t"][-1] == full["t"][-1]
    span = max(full["y"]) - min(full["y"])  # MinMaxLTTB keeps the envelope
    assert max(small["y"]) > max(full["y"]) - 0.02 * span
    assert min(small["y"]) < min(full["y"]) + 0.02 * span
    part = c.get(
        f"/api/v1/datasets/{ds}/window",
        params={"channels": "roll,pitch,yaw", "t0": 10, "t1": 20, "run": run_id, "points": 20000},
    ).json()
    assert part["t0"] == pytest.approx(10.0) and part["t1"] == pytest.approx(20.0)
    assert set(part["channels"]["yaw"]) == {"raw", "filtered", "reference"}
    ref = np.array(part["channels"]["yaw"]["reference"]["y"])
    t = np.array(part["channels"]["yaw"]["reference"]["t"])
    np.testing.assert_allclose(ref, np.degrees(0.3 * np.sin(2 * np.pi * 0.2 * t)), atol=1e-3)
    bad = c.get(f"/api/v1/datasets/{ds}/window", params={"channels": "acc_q"})
    assert bad.status_code == 400 and "unknown channel" in bad.json()["detail"]
    assert (
        c.get(
            f"/api/v1/datasets/{ds}/window", params={"channels": "acc_x", "points": 1}
        ).status_code
        == 422
    )


def test_preview_equals_the_full_run_in_the_window(shared) -> None:
    c, ds, _ = shared
    request = {"preset": "thesis", "sensors": {"gyr": {"cutoff_hz": 5.0}}}
    run = c.post(f"/api/v1/datasets/{ds}/filter", json=request).json()["run"]
    full = c.get(
        f"/api/v1/datasets/{ds}/window",
        params={"channels": "gyr_z", "t0": 20, "t1": 25, "points": 20000, "run": run["id"]},
    ).json()["channels"]["gyr_z"]["filtered"]
    prev = c.post(
        f"/api/v1/datasets/{ds}/preview",
        json={**request, "t0": 20, "t1": 25, "points": 20000, "channels": ["gyr_z"]},
    )
    assert prev.status_code == 200, prev.text
    body = prev.json()
    assert body["sensors"]["gyr"]["cutoff_hz"][0] == pytest.approx(5.0, rel=1e-9)
    assert body["sensors"]["gyr"]["margin_samples"] > 0
    np.testing.assert_allclose(body["sensors"]["gyr"]["q"], run["params"]["gyr"]["q"], rtol=1e-12)
    got = body["channels"]["gyr_z"]["filtered"]
    assert got["t"] == full["t"]
    np.testing.assert_allclose(got["y"], full["y"], rtol=0, atol=2e-5 * np.abs(full["y"]).max())
    assert body["server_ms"] >= 0.0  # how long is a benchmark's question, not a unit test's


def test_invalid_tuning_is_a_readable_422_or_400(shared) -> None:
    c, ds, _ = shared
    r = c.post(f"/api/v1/datasets/{ds}/filter", json={"preset": "bogus"})
    assert r.status_code == 422 and "preset" in r.json()["detail"]
    r = c.post(f"/api/v1/datasets/{ds}/filter", json={"sensors": {"acc": {"q": -1}}})
    assert r.status_code == 422 and "q" in r.json()["detail"]
    r = c.post(f"/api/v1/datasets/{ds}/filter", json={"sensors": {"acc": {"q": [1, 2]}}})
    assert r.status_code == 422
    r = c.post(
        f"/api/v1/datasets/{ds}/filter", json={"sensors": {"acc": {"q": 1e-3, "cutoff_hz": 3}}}
    )
    assert r.status_code == 400 and "not both" in r.json()["detail"]
    r = c.post(
        f"/api/v1/datasets/{ds}/filter",
        content=b"{not json",
        headers={"Content-Type": "application/json"},
    )
    assert r.status_code == 422
    r = c.post(f"/api/v1/datasets/{ds}/filter", json={"estimator": "ouija"})
    assert r.status_code == 422 and "estimator" in r.json()["detail"]


def test_per_sensor_presets_and_disabled_sensors(shared) -> None:
    c, ds, _ = shared
    body = {
        "preset": "thesis",
        "sensors": {"acc": {"preset": "noise-model"}, "mag": {"enabled": False}},
    }
    run = c.post(f"/api/v1/datasets/{ds}/filter", json=body).json()["run"]
    assert run["params"]["acc"]["preset"] == "noise-model"
    assert run["params"]["gyr"]["preset"] == "thesis"
    # noise model: R = N^2 fs with the generator's N = 0.002 m/s^2/sqrt(Hz)
    np.testing.assert_allclose(run["params"]["acc"]["r"], 0.002**2 * 100, rtol=0.2)
    assert run["params"]["mag"]["enabled"] is False
    win = c.get(
        f"/api/v1/datasets/{ds}/window",
        params={"channels": "mag_x", "points": 20000, "run": run["id"]},
    ).json()
    assert win["channels"]["mag_x"]["filtered"]["y"] == win["channels"]["mag_x"]["raw"]["y"]


def _assert_export_is_the_stored_run(
    c, ds: str, run_id: str, exported: dict[str, np.ndarray]
) -> None:
    """Every exported column equals, bit for bit, what the store holds for the run: the
    filtered channels and the raw / filtered attitude of the run's Parquet file, t and the
    reference of the dataset."""
    store = c.app.state.services.store
    stored = store.run_columns(run_id).columns
    data = store.arrays(ds)
    np.testing.assert_array_equal(exported["t"], data.t)
    assert data.log.q_ref is not None
    for j, name in enumerate(("qw", "qx", "qy", "qz")):
        np.testing.assert_array_equal(exported[name], data.log.q_ref[:, j], err_msg=name)
    channels = [f"{s}_{a}" for s in ("acc", "gyr", "mag") for a in "xyz"]
    attitude = [f"{n}_{k}" for k in ("raw", "filtered") for n in ("roll", "pitch", "yaw")]
    for name in channels + attitude:
        col = f"{name}_deg" if name in attitude else name
        assert col in exported, col
        np.testing.assert_array_equal(exported[col], stored[name], err_msg=col)
    # the filter and the estimator did something: filtered is not the raw signal
    assert not np.array_equal(stored["acc_x"], data.log.acc[:, 0])
    assert not np.array_equal(stored["yaw_filtered"], stored["yaw_raw"])


def test_export_csv_round_trips_and_is_formula_safe(shared, tmp_path: Path) -> None:
    c, ds, run_id = shared
    r = c.get(f"/api/v1/runs/{run_id}/export.csv")
    assert r.status_code == 200 and r.headers["content-type"].startswith("text/csv")
    assert "attachment" in r.headers["content-disposition"]
    text = r.text
    lines = text.splitlines()
    comments = [ln for ln in lines if ln.startswith("#")]
    assert any(ln.startswith("# parameters acc: ") and " q=[" in ln for ln in comments)
    assert any("verdict:" in ln for ln in comments)
    for ln in comments:  # a spreadsheet reads these as rows: one cell each, never a formula
        assert not any(ch in ln for ch in ',;\t"'), ln
    header = next(ln for ln in lines if not ln.startswith("#")).split(",")
    assert header[:7] == ["t", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]
    for col in ("qw", "roll_raw_deg", "yaw_filtered_deg"):
        assert col in header
    rows = list(csv.reader(io.StringIO("\n".join(ln for ln in lines if not ln.startswith("#")))))
    for row in rows[1:]:
        for cell in row:
            assert cell[:1] not in ("=", "+", "@", "\t", "\r")
            float(cell)  # every cell is a number (a leading '-' is a sign, not a formula)
    assert len(rows) - 1 == 4000
    path = tmp_path / "out.csv"
    path.write_text(text)
    back = load(path)
    exported = {
        name: np.array([float(row[j]) for row in rows[1:]]) for j, name in enumerate(header)
    }
    _assert_export_is_the_stored_run(c, ds, run_id, exported)
    np.testing.assert_array_equal(back.acc[:, 0], exported["acc_x"])
    part = c.get(f"/api/v1/runs/{run_id}/export.csv", params={"t0": 10, "t1": 11.995})
    body = [ln for ln in part.text.splitlines() if ln and not ln.startswith("#")]
    assert len(body) - 1 == 200  # 10.00 .. 11.99 s at 100 Hz
    assert any(ln.startswith("# range:") for ln in part.text.splitlines())
    empty = c.get(f"/api/v1/runs/{run_id}/export.csv", params={"t0": 500, "t1": 600})
    assert empty.status_code == 400


def test_long_logs_run_as_jobs_with_sse_and_cancel(tmp_path: Path) -> None:
    with make_client(tmp_path / "d", job_threshold_samples=1000, max_concurrent_jobs=1) as c:
        ds = upload(c, imu_csv(n=3000))["dataset"]["id"]
        r = c.post(f"/api/v1/datasets/{ds}/filter", json={})
        assert r.status_code == 202
        job_id = r.json()["job_id"]
        events = []
        with c.stream("GET", f"/api/v1/jobs/{job_id}/events") as stream:
            for line in stream.iter_lines():
                if line.startswith("data: "):
                    events.append(json.loads(line[6:]))
        assert events[-1]["status"] == "done" and events[-1]["progress"] == 1.0
        progress = [e["progress"] for e in events]
        assert progress == sorted(progress)
        run = c.get(f"/api/v1/runs/{r.json()['run_id']}").json()
        assert run["status"] == "done" and run["job"]["status"] == "done"
        # two queued behind one worker: cancelling the second before it starts always works
        first = c.post(f"/api/v1/datasets/{ds}/filter", json={"smooth": True}).json()
        second = c.post(f"/api/v1/datasets/{ds}/filter", json={}).json()
        cancelled = c.delete(f"/api/v1/jobs/{second['job_id']}").json()
        # queued: cancelled at once; already started (the first finished first on a busy
        # machine): the cancel is requested and the job stops at its next check, or finishes
        assert cancelled["status"] in ("cancelled", "running", "done")
        deadline = time.monotonic() + 30
        for job in (first, second):
            while c.get(f"/api/v1/jobs/{job['job_id']}").json()["status"] not in (
                "done",
                "failed",
                "cancelled",
            ):
                assert time.monotonic() < deadline
                time.sleep(0.05)
        state = c.get(f"/api/v1/runs/{second['run_id']}").json()
        if cancelled["status"] == "running":
            assert state["status"] in ("cancelled", "done")
        else:
            assert state["status"] == cancelled["status"]
        assert c.get("/api/v1/jobs/0123456789abcdef").status_code == 404


def test_restart_keeps_datasets_and_runs_and_fails_interrupted_jobs(tmp_path: Path) -> None:
    data = tmp_path / "d"
    with make_client(data) as c:
        ds = upload(c, imu_csv(n=1500))["dataset"]["id"]
        run_id = c.post(f"/api/v1/datasets/{ds}/filter", json={}).json()["run_id"]
        before = c.get(
            f"/api/v1/datasets/{ds}/window",
            params={"channels": "acc_x", "run": run_id, "points": 20000},
        ).json()
    db = sqlite3.connect(data / "catalog.sqlite3")
    with db:
        db.execute(
            "INSERT INTO jobs (id, kind, status, progress, message, created, updated)"
            " VALUES ('00000000deadbeef', 'filter', 'running', 0.5, 'x', 0, 0)"
        )
    db.close()
    (data / "tmp" / "half-upload.part").write_bytes(b"t,acc_x\n0,1\n")
    (data / "datasets" / "ffffffffffffffff.parquet").write_bytes(b"orphan")
    with make_client(data) as c:
        assert [d["id"] for d in c.get("/api/v1/datasets").json()["datasets"]] == [ds]
        assert c.get(f"/api/v1/runs/{run_id}").json()["status"] == "done"
        after = c.get(
            f"/api/v1/datasets/{ds}/window",
            params={"channels": "acc_x", "run": run_id, "points": 20000},
        ).json()
        assert after["channels"] == before["channels"]
        job = c.get("/api/v1/jobs/00000000deadbeef").json()
        assert job["status"] == "failed" and "restart" in job["error"]
        assert c.get(f"/api/v1/runs/{run_id}/export.csv").status_code == 200
    assert not (data / "tmp" / "half-upload.part").exists()
    assert not (data / "datasets" / "ffffffffffffffff.parquet").exists()


def test_export_comments_cannot_smuggle_a_formula_cell(tmp_path: Path) -> None:
    with make_client(tmp_path / "d") as c:
        r = c.post(
            "/api/v1/datasets",
            params={"filename": "log.csv", "name": 'x,=HYPERLINK("http://evil");\t=1+1'},
            content=imu_csv(n=800),
        )
        ds = r.json()["dataset"]["id"]
        run_id = c.post(f"/api/v1/datasets/{ds}/filter", json={}).json()["run_id"]
        text = c.get(f"/api/v1/runs/{run_id}/export.csv").text
        for row in csv.reader(io.StringIO(text)):
            for cell in row:
                assert not cell.lstrip().startswith(("=", "+", "@")), cell
        assert "HYPERLINK" in text  # the name is kept, as harmless text


def test_two_sessions_keep_their_own_runs(tmp_path: Path) -> None:
    data = tmp_path / "d"
    with make_client(data) as a, make_client(tmp_path / "other") as b:
        ds = upload(a, imu_csv(n=2000))["dataset"]["id"]
        ra = a.post(
            f"/api/v1/datasets/{ds}/filter", json={"sensors": {"acc": {"cutoff_hz": 1.0}}}
        ).json()
        rb = a.post(
            f"/api/v1/datasets/{ds}/filter", json={"sensors": {"acc": {"cutoff_hz": 20.0}}}
        ).json()
        wa = a.get(
            f"/api/v1/datasets/{ds}/window",
            params={"channels": "acc_x", "run": ra["run_id"], "points": 20000},
        ).json()
        wb = a.get(
            f"/api/v1/datasets/{ds}/window",
            params={"channels": "acc_x", "run": rb["run_id"], "points": 20000},
        ).json()
        ya = np.array(wa["channels"]["acc_x"]["filtered"]["y"])
        yb = np.array(wb["channels"]["acc_x"]["filtered"]["y"])
        assert np.std(ya) < np.std(yb)  # the 1 Hz run is smoother than the 20 Hz one
        assert a.get(f"/api/v1/runs/{ra['run_id']}").json()["params"]["acc"]["cutoff_hz"][
            0
        ] == pytest.approx(1.0)
        assert b.get("/api/v1/datasets").json()["datasets"] == []  # another store, untouched
        assert b.get(f"/api/v1/datasets/{ds}").status_code == 404


def test_demo_datasets_on_an_empty_store(tmp_path: Path) -> None:
    with make_client(tmp_path / "d", demo=True) as c:
        listed = c.get("/api/v1/datasets").json()["datasets"]
        assert [d["id"] for d in listed] == ["demo", "demo-static"]  # newest first
        meta = c.get("/api/v1/datasets/demo").json()
        assert meta["n"] > 1000 and meta["has_reference"]
        # the static recording is what the Allan panel characterizes: no motion warning there,
        # and the white noise is identified on every gyro axis
        allan = c.get("/api/v1/datasets/demo-static/allan").json()
        gyr = allan["sensors"]["gyr"]
        assert not gyr["note"]
        assert all(v is not None for v in gyr["params"]["white"])
        assert allan["kalibr_yaml"] and "gyroscope_random_walk" in allan["kalibr_yaml"]
        moving = c.get("/api/v1/datasets/demo/allan").json()
        assert "moves" in (moving["sensors"]["gyr"]["note"] or "")
    with make_client(tmp_path / "d", demo=True) as c:  # not stored twice
        assert len(c.get("/api/v1/datasets").json()["datasets"]) == 2


def test_best_for_attitude_is_a_job_with_the_searched_setting(tmp_path: Path) -> None:
    with make_client(tmp_path / "d") as c:
        ds = upload(c, imu_csv(n=3000))["dataset"]["id"]
        r = c.post(
            f"/api/v1/datasets/{ds}/filter",
            json={"preset": "best-for-attitude", "estimator": "imulab"},
        )
        assert r.status_code == 202  # a search: a job even for a short log
        job = r.json()["job_id"]
        deadline = time.monotonic() + 60
        while c.get(f"/api/v1/jobs/{job}").json()["status"] not in ("done", "failed"):
            assert time.monotonic() < deadline
            time.sleep(0.05)
        run = c.get(f"/api/v1/runs/{r.json()['run_id']}").json()
        assert run["status"] == "done", run["error"]
        tuning = run["summary"]["tuning"]
        assert "grid" not in tuning and tuning["estimator"] == "imulab"
        for sensor, cutoff in tuning["setting"].items():
            p = run["params"][sensor]
            assert p["preset"] == "best-for-attitude"
            if cutoff is None:
                assert p["enabled"] is False
            else:
                assert p["cutoff_hz"][0] == pytest.approx(cutoff, rel=1e-9)
        # the search starts from "no filter" and keeps only gains: never worse on its half
        best, none = tuning["best"]["tune"], tuning["no_filter"]["tune"]
        assert best["total_rmse_deg"] <= none["total_rmse_deg"]
        prev = c.post(
            f"/api/v1/datasets/{ds}/preview",
            json={"preset": "best-for-attitude", "channels": ["acc_x"]},
        )
        assert prev.status_code == 400 and "POST /filter" in prev.json()["detail"]
        no_ref = upload(c, imu_csv(n=1500, reference=False))["dataset"]["id"]
        r = c.post(f"/api/v1/datasets/{no_ref}/filter", json={"preset": "best-for-attitude"})
        job = r.json()["job_id"]
        while c.get(f"/api/v1/jobs/{job}").json()["status"] not in ("done", "failed"):
            time.sleep(0.05)
        failed = c.get(f"/api/v1/jobs/{job}").json()
        assert failed["status"] == "failed" and "reference" in failed["error"]


def test_the_array_cache_is_bounded_in_bytes(tmp_path: Path) -> None:
    from imulab.service.store import Store, _nbytes

    logs = [load(imu_csv(n=4000, seed=i), filename=f"{i}.csv") for i in range(3)]
    store = Store(tmp_path / "d", cache_size=4)
    ids = [store.add_dataset(logs[0], "0.csv")["id"]]
    one = _nbytes(store.arrays(ids[0]))  # the arrays of one dataset (~0.9 MB)
    store._cache_bytes = int(2.5 * one)  # room for two
    ids += [store.add_dataset(log, f"{i}.csv")["id"] for i, log in enumerate(logs) if i]
    held = list(store._cache)
    assert held == [f"d:{i}" for i in ids[-2:]]
    again = store.arrays(ids[0])  # evicted ones are read back from Parquet, identically
    np.testing.assert_array_equal(again.log.acc, logs[0].acc)
    np.testing.assert_array_equal(again.log.q_ref, logs[0].q_ref)
    store.close()


def test_a_log_without_gyroscope_is_filtered_without_attitude(client) -> None:
    rng = np.random.default_rng(5)
    rows = np.column_stack([np.arange(500) / 100, rng.normal(0, 0.02, (500, 3)) + [0, 0, 9.81]])
    text = "t,acc_x,acc_y,acc_z\n" + "\n".join(",".join(f"{v:.9g}" for v in r) for r in rows)
    ds = upload(client, text.encode())["dataset"]["id"]
    run = client.post(f"/api/v1/datasets/{ds}/filter", json={}).json()["run"]
    assert run["summary"]["estimator"] is None and run["summary"]["errors"] is None
    assert "accelerometer and a gyroscope" in run["summary"]["verdict"]
    win = client.get(
        f"/api/v1/datasets/{ds}/window", params={"channels": "acc_x,roll", "run": run["id"]}
    ).json()
    assert set(win["channels"]) == {"acc_x"}  # no attitude series to show
    assert client.get(f"/api/v1/runs/{run['id']}/export.csv").status_code == 200
