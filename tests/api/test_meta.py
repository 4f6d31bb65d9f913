"""GET /api/v1/meta serves the registries and the one default of each."""

from __future__ import annotations

import importlib.util

from imulab.core import estimators
from imulab.core.attitude import ESTIMATORS
from imulab.core.kalman import FILTER_PRESETS, PRESETS
from imulab.io.formats import formats


def test_meta_lists_every_registered_estimator_preset_and_format(client) -> None:
    r = client.get("/api/v1/meta")
    assert r.status_code == 200, r.text
    body = r.json()
    assert [e["name"] for e in body["estimators"]] == list(ESTIMATORS)
    assert [p["name"] for p in body["presets"]] == [p.name for p in FILTER_PRESETS]
    assert [f["name"] for f in body["formats"]] == [f.name for f in formats()]
    assert body["default_estimator"] == "imulab" == estimators.DEFAULT_ESTIMATOR
    assert body["default_preset"] in PRESETS
    by_name = {e["name"]: e for e in body["estimators"]}
    thesis = {o["name"]: o for o in by_name["thesis-ekf"]["options"]}
    assert thesis["r_acc"]["default"] == 5e5 and thesis["init"]["default"] == "identity"
    assert by_name["imulab-offline"]["online"] is False and by_name["imulab"]["online"] is True
    assert by_name["vqf"]["available"] is (importlib.util.find_spec("vqf") is not None)
    best = next(p for p in body["presets"] if p["name"] == "best-for-attitude")
    assert best["needs_reference"] and best["search"]
    offered = body["upload_suffixes"]
    for suffix in (".csv", ".gz", ".zst", ".zip", ".parquet", ".bag", ".mcap", ".ulg"):
        assert suffix in offered
    assert len(offered) == len(set(offered))


def test_meta_is_described_in_the_openapi_schema(client) -> None:
    schema = client.get("/openapi.json").json()
    answer = schema["paths"]["/api/v1/meta"]["get"]["responses"]["200"]["content"]
    assert answer["application/json"]["schema"]["$ref"].endswith("/Meta")
