"""Suite-wide hooks: with ``IMULAB_REQUIRE_SHARED=1`` a test skipped for want of the shared
reference data fails instead (CI has the data, so such a skip means a broken path)."""

from __future__ import annotations

import os
from collections.abc import Generator

import pytest
from shareddata import MISSING


def _require_shared() -> bool:
    return os.environ.get("IMULAB_REQUIRE_SHARED", "") == "1"


def _is_missing_data_skip(item: pytest.Item, report: pytest.TestReport) -> bool:
    """A skip whose reason says the shared data is missing, or any skip of a `shared` test."""
    return MISSING in str(report.longrepr) or item.get_closest_marker("shared") is not None


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(
    item: pytest.Item, call: pytest.CallInfo[None]
) -> Generator[None, pytest.TestReport, None]:
    outcome = yield
    report: pytest.TestReport = outcome.get_result()  # type: ignore[assignment]
    if report.skipped and _require_shared() and _is_missing_data_skip(item, report):
        report.outcome = "failed"
        report.longrepr = (
            f"IMULAB_REQUIRE_SHARED=1 and this test skipped for want of the shared data: "
            f"{report.longrepr}"
        )
