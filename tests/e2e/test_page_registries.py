"""The page builds its estimator and preset menus from GET /api/v1/meta (the registries).

Oracle: the registries themselves (imulab.core.estimators, imulab.core.kalman.FILTER_PRESETS);
a menu written by hand in index.html or a JavaScript list would drift from them.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest
from e2e_server import offline_page

from imulab.core import estimators
from imulab.core.kalman import FILTER_PRESETS

pytestmark = pytest.mark.e2e

READY = "document.getElementById('status').textContent === 'ready'"
TUNING_BUILT = "document.querySelectorAll('#sensor-tuning fieldset').length > 0"

_spec = importlib.util.spec_from_file_location(
    "apidata", Path(__file__).resolve().parents[1] / "api" / "apidata.py"
)
assert _spec is not None and _spec.loader is not None
_api = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(_api)


def test_estimator_and_preset_menus_follow_the_registries(browser, server, tmp_path) -> None:
    blocked: list[str] = []
    page = offline_page(browser, server, blocked)
    page.goto(server.url + "/")
    page.wait_for_function(READY, timeout=20000)
    menu = page.eval_on_selector_all(
        '[data-testid="estimator"] option', "els => els.map(e => [e.value, e.disabled])"
    )
    assert [name for name, _ in menu] == [e.name for e in estimators.estimators()]
    assert [off for _, off in menu] == [not e.available() for e in estimators.estimators()]
    assert page.eval_on_selector('[data-testid="estimator"]', "el => el.value") == "imulab"
    csv = tmp_path / "with_reference.csv"
    csv.write_bytes(_api.imu_csv(n=3000))  # acc, gyr, mag and a reference orientation
    page.set_input_files('[data-testid="upload-input"]', str(csv))
    page.wait_for_function(f"{TUNING_BUILT} && {READY}", timeout=30000)
    shown = page.eval_on_selector_all(
        '[data-testid="preset-acc"] option', "els => els.map(e => e.value)"
    )
    # a log with a reference: every registered preset, in the registry's order
    assert shown == [p.name for p in FILTER_PRESETS]
    assert not blocked
    page.context.close()
