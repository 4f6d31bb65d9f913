"""A unit chosen by hand in the upload mapping is checked against the header and the magnitudes."""

from __future__ import annotations

import json

import numpy as np
import pytest
from fastapi.testclient import TestClient

from imulab.io.unit_checks import PLAUSIBLE, median_norm


def _csv(header: list[str], acc: float, gyr_deg_s: float, n: int = 400) -> bytes:
    """A 100 Hz log: acc_z = ``acc`` (in the file's unit), gyr_z = ``gyr_deg_s`` (ditto)."""
    rng = np.random.default_rng(1)
    t = np.arange(n) / 100.0
    cols = [t, *(1e-3 * rng.standard_normal((2, n))), acc + 1e-3 * rng.standard_normal(n)]
    cols += [*(1e-2 * rng.standard_normal((2, n))), gyr_deg_s + 1e-2 * rng.standard_normal(n)]
    rows = "\n".join(",".join(f"{v:.6g}" for v in r) for r in np.column_stack(cols))
    return (",".join(header) + "\n" + rows + "\n").encode()


PLAIN = ["t", "acc_x", "acc_y", "acc_z", "gyr_x", "gyr_y", "gyr_z"]
WITH_UNITS = ["t", "acc_x", "acc_y", "acc_z", "gyr_x (deg/s)", "gyr_y (deg/s)", "gyr_z (deg/s)"]


def _dry_run(client: TestClient, data: bytes, mapping: dict | None) -> object:
    params = {"filename": "log.csv", "dry_run": 1}
    if mapping is not None:
        params["mapping"] = json.dumps(mapping)
    return client.post("/api/v1/datasets", params=params, content=data)


def test_an_override_that_contradicts_the_header_is_refused(client: TestClient) -> None:
    data = _csv(WITH_UNITS, 9.81, 200.0)
    assert _dry_run(client, data, None).status_code == 200  # as the header says: fine
    res = _dry_run(client, data, {"units": {"gyr": "rad/s"}})
    assert res.status_code == 400
    detail = res.json()["detail"]
    assert "contradicts the header" in detail and "deg/s" in detail and "rad/s" in detail


def test_an_override_with_implausible_magnitudes_is_refused(client: TestClient) -> None:
    data = _csv(PLAIN, 9.81, 200.0)  # 200 deg/s in a file without units
    ok = _dry_run(client, data, {"units": {"gyr": "deg/s"}})
    assert ok.status_code == 200, ok.text
    res = _dry_run(client, data, {"units": {"gyr": "rad/s"}})  # 200 rad/s = 11,459 deg/s
    assert res.status_code == 400
    detail = res.json()["detail"]
    assert "gyr" in detail and "rad/s" in detail and "1.146e+04 deg/s" in detail
    res = _dry_run(client, data, {"units": {"acc": "mg"}})  # 9.81 mg: no gravity at all
    assert res.status_code == 400 and "acc" in res.json()["detail"]


def test_median_norm_and_the_plausible_gyro_bound() -> None:
    samples = np.array([[3.0, 4.0, 0.0], [0.0, 0.0, 1.0], [np.nan, 0.0, 0.0]])
    assert median_norm(samples) == pytest.approx(3.0)  # median of 5 and 1, the NaN row dropped
    low, high, unit, factor = PLAUSIBLE["gyr"]
    assert unit == "deg/s" and high * factor == pytest.approx(4000.0)
