"""The reference recordings for tests, found through the package's one resolver.

``imulab.resources.shared_data_dir`` honours ``$IMULAB_SHARED_DATA`` and otherwise looks for a
``shared/data`` folder beside the checkout. A test that needs a file calls :func:`shared_file`
(or carries :func:`needs_shared`); both skip with :data:`MISSING` in the reason, and the root
conftest turns such a skip into a failure when ``IMULAB_REQUIRE_SHARED=1``.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from imulab.resources import shared_data_dir

MISSING = "shared reference data missing"


def shared_path(*parts: str) -> Path | None:
    """The path of ``parts`` inside the shared data folder, or None if it is not there."""
    root = shared_data_dir()
    if root is None:
        return None
    path = root.joinpath(*parts)
    return path if path.exists() else None


def shared_file(*parts: str) -> Path:
    """The path of ``parts`` inside the shared data folder; skips the calling test without it."""
    path = shared_path(*parts)
    if path is None:
        pytest.skip(f"{MISSING}: {'/'.join(parts)} (set IMULAB_SHARED_DATA)")
    return path


def needs_shared(*parts: str) -> pytest.MarkDecorator:
    """A skipif mark for a module or test that reads ``parts`` from the shared data folder."""
    return pytest.mark.skipif(
        shared_path(*parts) is None, reason=f"{MISSING}: {'/'.join(parts)} (set IMULAB_SHARED_DATA)"
    )


def broad_trials() -> list[Path]:
    """Every BROAD trial file in the shared data (sorted by trial number; [] without the data)."""
    folder = shared_path("broad")
    return sorted(folder.glob("[0-9][0-9]_*.csv.gz")) if folder is not None else []


def readme_text() -> str:
    """The shared data's README.md (skips the calling test without it)."""
    return shared_file("README.md").read_text(encoding="utf-8")


def broad_missing_rows_range() -> tuple[int, int]:
    """The README's "NaN rows ... (A to B rows in the trials here)" range of lost reference rows."""
    text = " ".join(readme_text().split())
    found = re.search(r"lost the body \(([\d,]+) to ([\d,]+) rows", text)
    assert found, "the shared data README no longer states the range of missing reference rows"
    return int(found[1].replace(",", "")), int(found[2].replace(",", ""))


def broad_readme_trials() -> list[str]:
    """The two-digit trial numbers the README's "Trials here:" sentence lists, in order."""
    text = " ".join(readme_text().split())
    found = re.search(r"Trials here:(.*?)`trials\.json`", text)
    assert found, "the shared data README no longer lists the BROAD trials here"
    return sorted(set(re.findall(r"\b(\d{2})\b", found[1])))


def broad_vqf_figures() -> dict[str, tuple[float, float]]:
    """The README's VQF 2.1.2 (9D, defaults) total / inclination RMSE in deg per BROAD trial
    ("1.38 / 0.43 deg (02), 0.99 / 0.35 (05), ..."); {} without the data."""
    if shared_path("README.md") is None:
        return {}
    text = " ".join(readme_text().split())
    section = text[text.index("Known good figures") : text.index("A plain quaternion EKF")]
    found = re.findall(r"(\d+\.\d+) / (\d+\.\d+)(?: deg)? \((\d{2})\)", section)
    return {trial: (float(total), float(incl)) for total, incl, trial in found}
