"""The public Allan call on two cores: the helper thread's share (the long taus' sums, the noise
identification, the edf) gives the same bits as one thread doing everything, on every path
(1-d, several axes, a busy helper, bad samples, calls from many threads at once)."""

from __future__ import annotations

import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from imulab import _core
from imulab.core import allan, allan_ci
from imulab.core.allan import AllanResult, allan_deviation, tau_grid
from imulab.errors import InputError


@pytest.fixture(autouse=True)
def two_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    """The two-core path whatever the machine the tests run on."""
    monkeypatch.setattr(allan, "_cores", lambda: 2)


def serial(y: np.ndarray, fs: float, taus: str) -> AllanResult:
    """allan_deviation with the helper thread taken: the one-thread path."""
    with allan._helper_free:
        return allan_deviation(y, fs, taus)


def assert_same(a: AllanResult, b: AllanResult) -> None:
    for name in ("tau", "m", "adev", "lo", "hi", "n_terms", "edf", "alpha"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.notes == b.notes


def red_noise(n: int, k: int, seed: int) -> np.ndarray:
    """White plus random-walk rate noise (n, k): alpha changes along the taus."""
    rng = np.random.default_rng(seed)
    y = rng.standard_normal((n, k)) + np.cumsum(0.01 * rng.standard_normal((n, k)), axis=0)
    return np.ascontiguousarray(y[:, 0] if k == 1 else y)


@pytest.mark.parametrize("taus", ["octave", "dense"])
@pytest.mark.parametrize("k", [1, 3])
def test_two_cores_give_the_bits_of_one(taus: str, k: int) -> None:
    y = red_noise(190_001, k, seed=k)
    m = tau_grid(y.shape[0], 100.0, taus)
    assert 0 < allan._split(y.shape[0], m) <= m.size  # the two-core path is the one tested
    assert_same(allan_deviation(y, 100.0, taus), serial(y, 100.0, taus))


def test_the_split_balances_the_two_shares() -> None:
    n = 190_001
    m = tau_grid(n, 1.0, "dense")
    s = allan._split(n, m)
    sums = (n - 2 * m + 1).astype(float)
    points = np.minimum(-(-(n + 1) // m), allan_ci.NOISE_ID_MAX_POINTS)
    other = allan.NOISE_POINT_COST * points.sum() + allan.EDF_TAU_COST * m.size
    mine, theirs = sums[:s].sum(), other + sums[s:].sum()
    assert mine >= theirs > mine - sums[s - 1]  # the first s where this thread has no less
    # short logs stay on one thread: the hand-off would cost more than it saves
    assert allan._split(1000, tau_grid(1000, 1.0, "octave")) == 0


def test_noise_heavy_grids_leave_every_sum_to_this_thread() -> None:
    # octave taus on 190,001 samples: the identification outweighs all the sums
    m = tau_grid(190_001, 1.0, "octave")
    assert allan._split(190_001, m) == m.size
    y = red_noise(190_001, 1, seed=7)
    assert_same(allan_deviation(y, 1.0, "octave"), serial(y, 1.0, "octave"))


def test_bad_sample_found_by_the_phase_build_names_the_row() -> None:
    y = red_noise(190_001, 3, seed=3)
    y[123_456, 2] = np.inf
    with pytest.raises(InputError, match=r"row 123456, column 2"):
        allan_deviation(y, 1.0, "dense")
    with pytest.raises(InputError, match=r"row 123456, column 2"):
        serial(y, 1.0, "dense")


def test_concurrent_callers_share_one_helper() -> None:
    ys = [red_noise(190_001, 1, seed=s) for s in range(6)]
    expected = [serial(y, 10.0, "dense") for y in ys]
    barrier = threading.Barrier(6)

    def call(i: int) -> AllanResult:
        barrier.wait()
        return allan_deviation(ys[i], 10.0, "dense")

    with ThreadPoolExecutor(max_workers=6) as pool:
        results = list(pool.map(call, range(6)))
    for got, want in zip(results, expected, strict=True):
        assert_same(got, want)
    assert allan._helper_free.acquire(blocking=False)  # released after every call
    allan._helper_free.release()


def test_from_phase_binding_equals_the_whole_call_on_any_subset() -> None:
    y = red_noise(10_001, 1, seed=11)
    m = tau_grid(y.size, 1.0, "dense").astype(np.float64)
    whole = np.empty(m.size)
    _core.allan_overlapping(y, m, whole)
    phase = np.empty((1, y.size + 1))
    _core.allan_phase(y, phase)
    for part in (m[:1], m[5:17], np.ascontiguousarray(m[::3]), m[-2:]):
        out = np.empty(part.size)
        _core.allan_from_phase(phase[0], part, out)
        np.testing.assert_array_equal(out, whole[np.searchsorted(m, part)])
    with pytest.raises(ValueError, match=r"m\[0\]: 5001 exceeds"):
        _core.allan_from_phase(phase[0], [5001], np.empty(1))
    with pytest.raises(ValueError, match="out_avar: expected shape"):
        _core.allan_from_phase(phase[0], [1, 2], np.empty(3))
    with pytest.raises(ValueError, match="out_phase: expected shape"):
        _core.allan_phase(y, np.empty((2, y.size + 1)))
    bad = y.copy()
    bad[7] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        _core.allan_phase(bad, phase)
