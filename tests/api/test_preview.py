"""The window preview filters with the run's own tuning: its window equals the full run's."""

from __future__ import annotations

import numpy as np
import pytest
from apidata import imu_csv, make_client, upload

from imulab.service.preview import SETTLE

REQUESTS = [
    {"preset": "noise-model", "sensors": {"acc": {"preset": "thesis"}}},
    {"preset": "thesis", "sensors": {"gyr": {"preset": "noise-model", "cutoff_hz": 4.0}}},
    {"preset": "thesis", "smooth": True, "sensors": {"acc": {"cutoff_hz": 2.0}}},
]


@pytest.fixture(scope="module")
def dataset(tmp_path_factory: pytest.TempPathFactory):
    with make_client(tmp_path_factory.mktemp("preview")) as c:
        yield c, upload(c, imu_csv(n=4000))["dataset"]["id"]


@pytest.mark.parametrize("request_body", REQUESTS)
def test_preview_window_equals_the_same_samples_of_the_full_run(dataset, request_body) -> None:
    c, ds = dataset
    created = c.post(f"/api/v1/datasets/{ds}/filter", json=request_body)
    assert created.status_code == 201, created.text
    run = created.json()["run"]
    channels = ["acc_x", "gyr_z"]
    window = {"t0": 12.0, "t1": 17.0, "points": 20000}
    full = c.get(
        f"/api/v1/datasets/{ds}/window",
        params={"channels": ",".join(channels), "run": run["id"], **window},
    ).json()["channels"]
    prev = c.post(
        f"/api/v1/datasets/{ds}/preview", json={**request_body, **window, "channels": channels}
    )
    assert prev.status_code == 200, prev.text
    body = prev.json()
    for sensor in ("acc", "gyr"):
        assert body["sensors"][sensor]["q"] == pytest.approx(run["params"][sensor]["q"], rel=1e-12)
        assert body["sensors"][sensor]["r"] == pytest.approx(run["params"][sensor]["r"], rel=1e-12)
    for name in channels:
        got, want = body["channels"][name]["filtered"], full[name]["filtered"]
        assert got["t"] == want["t"]
        # the start-up error left at t0 is at most SETTLE of the first sample's distance from the
        # filtered value; bound that distance by the window's range (x2 for the JSON rounding)
        scale = np.ptp(want["y"])
        np.testing.assert_allclose(got["y"], want["y"], rtol=0, atol=2 * SETTLE * scale)
        assert not np.array_equal(got["y"], np.round(got["y"], 2))  # a real signal, not zeros
