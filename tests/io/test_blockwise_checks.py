"""The loader's whole-log statistics computed in blocks (no full-length temporaries) against
numpy on the whole array: the median step exactly (the sample rate's bits), the jitter's std,
min and max to rounding."""

from __future__ import annotations

import numpy as np
import pytest

from imulab.io import parsed_columns
from imulab.io.timebase import median_step_of, step_stats


def logs() -> dict[str, np.ndarray]:
    rng = np.random.default_rng(4)
    even = np.arange(3_000_001) / 100.0
    gaps = even.copy()
    gaps[1_000_000:] += 0.5  # one gap: the median is still the common step
    jitter = np.cumsum(0.01 + 1e-4 * rng.standard_normal(2_500_000))
    half = np.cumsum(np.where(np.arange(2_000_000) % 2 == 0, 0.01, 0.02))  # no majority step
    ns = (1_700_000_000_000_000_000 + np.arange(1_000_001) * 2_500_000).astype(np.float64)
    return {
        "even": even,
        "even, even count": even[:-1],
        "one gap": gaps,
        "jitter": jitter,
        "two steps": half,
        "ns epoch": ns - ns[0],
        "three samples": np.array([0.0, 0.01, 0.03]),
    }


@pytest.mark.parametrize("name", list(logs()))
def test_median_step_is_numpys_exactly(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(parsed_columns, "BLOCK_ROWS", 1 << 16)  # many blocks
    t = logs()[name]
    assert median_step_of(t) == float(np.median(np.diff(t)))


@pytest.mark.parametrize("name", ["even", "jitter", "two steps"])
def test_step_stats_match_numpy(name: str, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(parsed_columns, "BLOCK_ROWS", 1 << 16)
    t = logs()[name]
    dt = np.diff(t)
    median, std, low, high = step_stats(t)
    assert median == float(np.median(dt))
    assert std == pytest.approx(float(np.std(dt)), rel=1e-9, abs=1e-15)
    assert (low, high) == (float(dt.min()), float(dt.max()))
