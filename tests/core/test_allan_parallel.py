"""The public Allan call on two cores: the helper thread's share (the front of the phase, the
short taus' noise identification, the edf and bounds, the sums it claims) gives the same bits as
one thread doing everything, on every path (1-d, several axes, any cut, a busy or late helper,
bad samples, calls from many threads at once)."""

from __future__ import annotations

import multiprocessing
import threading
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest

from imulab import _core
from imulab.core import allan_ci, allan_parallel
from imulab.core.allan import AllanResult, allan_deviation, tau_grid
from imulab.errors import InputError


@pytest.fixture(autouse=True)
def two_cores(monkeypatch: pytest.MonkeyPatch) -> None:
    """The two-core path whatever the machine the tests run on."""
    monkeypatch.setattr(allan_parallel, "cores", lambda: 2)


def serial(y: np.ndarray, fs: float, taus: str) -> AllanResult:
    """allan_deviation with the helper thread taken: the one-thread path."""
    with allan_parallel.helper_free:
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
    assert (
        allan_parallel.noise_cut(y.shape[0], m) is not None
    )  # the two-core path is the one tested
    assert_same(allan_deviation(y, 100.0, taus), serial(y, 100.0, taus))


@pytest.mark.parametrize("taus", ["octave", "dense"])
def test_the_identification_is_cut_in_halves(taus: str) -> None:
    n = 190_001
    m = tau_grid(n, 1.0, taus)
    j = allan_parallel.noise_cut(n, m)
    assert j is not None and 0 < j < m.size
    points = np.minimum(-(-(n + 1) // m), allan_ci.NOISE_ID_MAX_POINTS)
    noise = np.where(points >= allan_ci.NOISE_ID_MIN_POINTS, points, 0) * allan_parallel.point_cost(
        m
    )
    half = noise.sum() / 2
    assert noise[:j].sum() >= half > noise[: j - 1].sum()  # the first j with the helper's half
    # short logs stay on one thread: the hand-off would cost more than it saves
    assert allan_parallel.noise_cut(1000, tau_grid(1000, 1.0, "octave")) is None
    assert allan_parallel.noise_cut(n, m) == j  # cached per grid, the same answer


def _column(y: np.ndarray, c: int = 0) -> tuple[allan_parallel.Column, np.ndarray]:
    phase = np.empty((1, y.shape[0] + 1))
    return allan_parallel.Column(y, c, phase, lambda: _core.allan_phase_mean(y, c)), phase


def test_any_cut_of_the_identification_gives_the_bits_of_one_thread() -> None:
    # long taus with fewer than NOISE_ID_MIN_POINTS points take the alpha of the last tau
    # identified, wherever the cut puts it: the helper carries alphas over all taus at once
    n = 190_001
    long_taus = np.arange(7_000, 90_000, 2_000)  # 28 .. 3 points each: none identified
    m = np.concatenate([[1, 2, 4], long_taus])
    y = red_noise(n, 1, seed=5)
    want = serial(y, 1.0, m.astype(float))
    assert (want.alpha[3:] == want.alpha[2]).all() and any("carried over" in t for t in want.notes)
    for j in (0, 1, 3, 10, m.size):
        col, _ = _column(y)
        out = np.empty(m.size)
        alpha, edf, factors, notes = allan_parallel.axis_shared(col, m, j, n, out)
        np.testing.assert_array_equal(alpha, want.alpha, err_msg=f"j = {j}")
        np.testing.assert_array_equal(edf, want.edf, err_msg=f"j = {j}")
        np.testing.assert_array_equal(np.sqrt(out), want.adev, err_msg=f"j = {j}")
        assert tuple(notes) == want.notes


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
    assert allan_parallel.helper_free.acquire(blocking=False)  # released after every call
    allan_parallel.helper_free.release()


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


def shared_sums(phase: np.ndarray, m: np.ndarray, cursor: np.ndarray) -> tuple[np.ndarray, int]:
    """allan_from_phase_shared from both ends at once on two threads: AVAR and how many taus
    the helper summed."""
    out = np.full(m.size, np.nan)
    with ThreadPoolExecutor(max_workers=1) as pool:
        theirs = pool.submit(_core.allan_from_phase_shared, phase, m, out, cursor, True)
        mine = _core.allan_from_phase_shared(phase, m, out, cursor, False)
        done = theirs.result()
    assert mine + done == m.size  # every tau claimed once
    return out, done


def test_shared_sums_claim_every_tau_once_and_give_the_bits_of_one_call() -> None:
    y = red_noise(100_001, 1, seed=13)
    phase = np.empty((1, y.size + 1))
    _core.allan_phase(y, phase)
    m = tau_grid(y.size, 1.0, "dense").astype(np.float64)
    whole = np.empty(m.size)
    _core.allan_from_phase(phase[0], m, whole)
    for _ in range(5):  # which thread claims what changes from run to run, the bits do not
        cursor = np.array([m.size << 32], dtype=np.int64)
        got, _ = shared_sums(phase[0], m, cursor)
        np.testing.assert_array_equal(got, whole)
        assert cursor[0] >> 32 == cursor[0] & 0xFFFFFFFF  # the range is used up
    # alone, one call claims all; a used-up cursor claims nothing and writes nothing
    out = np.full(m.size, np.nan)
    cursor = np.array([m.size << 32], dtype=np.int64)
    assert _core.allan_from_phase_shared(phase[0], m, out, cursor, True) == m.size
    np.testing.assert_array_equal(out, whole)
    out[:] = np.nan
    assert _core.allan_from_phase_shared(phase[0], m, out, cursor, False) == 0
    assert np.isnan(out).all()
    # a cursor over part of the taus sums that part only
    cursor = np.array([3 | (9 << 32)], dtype=np.int64)
    assert _core.allan_from_phase_shared(phase[0], m, out, cursor, False) == 6
    np.testing.assert_array_equal(out[3:9], whole[3:9])
    assert np.isnan(out[:3]).all() and np.isnan(out[9:]).all()


def test_shared_sums_refuse_a_bad_cursor() -> None:
    y = red_noise(1_001, 1, seed=2)
    phase = np.empty((1, y.size + 1))
    _core.allan_phase(y, phase)
    m, out = np.array([1.0, 2.0, 4.0]), np.empty(3)
    for bad in (
        np.zeros(2, dtype=np.int64),
        np.zeros(2, dtype=np.int32),  # 8 bytes, not one int64
        np.zeros(1, dtype=np.float64),  # 8 bytes, not an integer
        np.zeros(1, dtype=np.uint64),
        np.zeros(1, dtype=">i8"),  # not the host's byte order (the atomics would misread it)
        b"12345678",  # read-only
    ):
        with pytest.raises((ValueError, TypeError, BufferError), match="cursor|writable|read"):
            _core.allan_from_phase_shared(phase[0], m, out, bad, False)
    with pytest.raises(ValueError, match=r"cursor: range 0\.\.4 is not within the 3"):
        _core.allan_from_phase_shared(phase[0], m, out, np.array([4 << 32]), False)
    with pytest.raises(ValueError, match=r"cursor: range 3\.\.2"):
        _core.allan_from_phase_shared(phase[0], m, out, np.array([3 | (2 << 32)]), False)
    with pytest.raises(ValueError, match=r"m\[0\]: 501 exceeds"):
        _core.allan_from_phase_shared(phase[0], [501], out[:1], np.array([1 << 32]), False)


def test_a_flag_releases_a_waiting_thread_with_its_value() -> None:
    flag = np.zeros(1, dtype=np.int64)
    with ThreadPoolExecutor(max_workers=1) as pool:
        waiting = pool.submit(_core.flag_wait, flag)
        time.sleep(0.05)
        assert not waiting.done()  # still waiting: the flag is 0
        _core.flag_set(flag, -1)
        assert waiting.result(timeout=10) == -1
    assert flag[0] == -1 and _core.flag_wait(flag) == -1  # set: returns at once
    with pytest.raises(ValueError, match="cursor"):
        _core.flag_set(np.zeros(2, dtype=np.int64), 1)


def test_a_failed_phase_build_releases_the_waiting_helper() -> None:
    # the helper is woken before the mean is known and waits for it: a mean that raises
    # must release it (and the call must not return before the helper is done)
    m = tau_grid(190_001, 1.0, "octave")
    y, out = red_noise(190_001, 1, seed=2), np.empty(m.size)

    def bad_mean() -> float:
        raise InputError("samples: row 7 is NaN")

    col = allan_parallel.Column(y, 0, np.empty((1, 190_002)), bad_mean)
    with pytest.raises(InputError, match="row 7"):
        allan_parallel.axis_shared(col, m, 2, 190_001, out)
    assert allan_parallel._helper_pool().submit(lambda: 1).result(timeout=10) == 1  # free


def test_a_raise_after_the_build_waits_for_the_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    # the caller fails after the phase is built (here: in its noise identification) while the
    # helper is still at work on the caller's phase buffer: the call must not return before
    # the helper is done with it
    m = tau_grid(190_001, 1.0, "octave")
    y = red_noise(190_001, 1, seed=9)
    out = np.empty(m.size)
    main = threading.current_thread()
    helper_started = threading.Event()
    helper_done: list[float] = []
    real = allan_parallel.raw_noise_id

    def raw(ph: np.ndarray, mm: np.ndarray) -> np.ndarray:
        if threading.current_thread() is main:
            assert helper_started.wait(10)
            raise KeyboardInterrupt
        helper_started.set()
        time.sleep(0.2)
        result = real(ph, mm)
        helper_done.append(time.perf_counter())
        return result

    monkeypatch.setattr(allan_parallel, "raw_noise_id", raw)
    col, _ = _column(y)
    with pytest.raises(KeyboardInterrupt):
        allan_parallel.axis_shared(col, m, 2, 190_001, out)
    raised = time.perf_counter()
    assert helper_done and helper_done[-1] <= raised  # the helper had finished


def test_a_failing_helper_raises_in_the_caller(monkeypatch: pytest.MonkeyPatch) -> None:
    # the helper fails after the build (here: turning alphas into edf): the caller, waiting
    # for its sums, gets the helper's error instead of waiting for ever
    m = tau_grid(190_001, 1.0, "octave")
    y = red_noise(190_001, 1, seed=10)
    real = allan_parallel.noise_share

    def share(ph: np.ndarray, mm: np.ndarray, n: int, raw: np.ndarray | None = None) -> tuple:
        if threading.current_thread() is not threading.main_thread():
            raise MemoryError("helper out of memory")
        return real(ph, mm, n, raw)

    monkeypatch.setattr(allan_parallel, "noise_share", share)
    col, _ = _column(y)
    with pytest.raises(MemoryError, match="helper out of memory"):
        allan_parallel.axis_shared(col, m, 2, 190_001, np.empty(m.size))
    assert allan_parallel._helper_pool().submit(lambda: 1).result(timeout=10) == 1  # free


class _FailingSums:
    """_core with the caller's allan_from_phase_shared raising once the helper is summing."""

    def __init__(self, started: threading.Event, done: list[float]) -> None:
        self.started, self.done = started, done

    def __getattr__(self, name: str) -> object:
        return getattr(_core, name)

    def allan_from_phase_shared(self, *args: object) -> int:
        if threading.current_thread() is threading.main_thread():
            assert self.started.wait(10)
            raise KeyboardInterrupt
        self.started.set()
        summed = int(_core.allan_from_phase_shared(*args))
        time.sleep(0.2)  # still at work when the caller raises
        self.done.append(time.perf_counter())
        return summed


def test_a_raise_while_the_helper_sums_waits_for_it(monkeypatch: pytest.MonkeyPatch) -> None:
    # the caller fails after its raw alphas are handed over, while the helper sums into the
    # caller's out_avar: the call returns only once the helper is done writing
    m = tau_grid(190_001, 1.0, "octave")
    y = red_noise(190_001, 1, seed=11)
    started, done = threading.Event(), []
    monkeypatch.setattr(allan_parallel, "_core", _FailingSums(started, done))
    col, _ = _column(y)
    with pytest.raises(KeyboardInterrupt):
        allan_parallel.axis_shared(col, m, 2, 190_001, np.empty(m.size))
    raised = time.perf_counter()
    assert done and done[-1] <= raised


def test_one_call_fails_every_flag() -> None:
    flags = np.zeros(7, dtype=np.int64)
    _core.flag_set_all(flags, -1)
    assert (flags == -1).all()
    with pytest.raises(ValueError, match="int64"):
        _core.flag_set_all(np.zeros(3), -1)
    # a failed cursor holds no range: nothing is claimed, nothing written
    x, m, out = np.zeros(1001), np.array([1.0, 2.0]), np.full(2, np.nan)
    assert _core.allan_from_phase_shared(x, m, out, flags[6:7], False) == 0
    assert np.isnan(out).all()


def test_the_phase_in_two_ranges_in_either_order_has_the_bits_of_one_call() -> None:
    y = red_noise(190_001, 3, seed=4)
    whole, parts = np.empty((1, 190_002)), np.full((1, 190_002), np.nan)
    _core.allan_phase(y, whole, column=1)
    mean = _core.allan_phase_mean(y, 1)
    cut = allan_parallel.front_cut(190_001)
    assert cut % 1024 == 0 and 0.53 < cut / 190_001 <= 0.55
    assert _core.allan_phase_range(y, parts, 1, mean, cut, 190_001) is True  # the back first
    assert np.isnan(parts[0, : cut + 1]).all()  # nothing of the front written
    assert _core.allan_phase_range(y, parts, 1, mean, 0, cut) is True
    np.testing.assert_array_equal(parts, whole)
    # a claimed range is built once: the second claimant is told and writes nothing
    claim, again = np.zeros(1, dtype=np.int64), np.full((1, 190_002), np.nan)
    assert _core.allan_phase_range(y, again, 1, mean, 0, cut, claim) is True
    assert claim[0] == 1
    assert _core.allan_phase_range(y, again, 1, mean, cut, 190_001, claim) is False
    assert np.isnan(again[0, cut + 1 :]).all()
    unclaimed = np.zeros(1, dtype=np.int64)
    with pytest.raises(ValueError, match="multiple of 1024"):
        _core.allan_phase_range(y, parts, 1, mean, 1000, 190_001, unclaimed)
    assert unclaimed[0] == 0  # a refused range claims nothing
    with pytest.raises(ValueError, match="not a range"):
        _core.allan_phase_range(y, parts, 1, mean, 2048, 1024)
    with pytest.raises(ValueError, match="column"):
        _core.allan_phase_mean(y, 3)
    with pytest.raises(ValueError, match="cursor"):
        _core.allan_phase_range(y, parts, 0, mean, 0, cut, np.zeros(2, np.int64))
    bad = y.copy()
    bad[150_000, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        _core.allan_phase_mean(bad, 1)


Flag = np.ndarray | None


class _SlowBack(allan_parallel.Column):
    """A column whose back range waits until the helper has started identifying the noise."""

    front_noise: threading.Event

    def build(self, mean: float, i0: int, i1: int, claim: Flag = None, done: Flag = None) -> bool:
        if i0 > 0:  # the back, on the calling thread
            assert self.front_noise.wait(10)
        return super().build(mean, i0, i1, claim, done)


def test_the_helper_identifies_the_fronts_taus_while_the_back_is_built(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # m = 1 reads the first NOISE_ID_MAX_POINTS phase points, within the front the helper
    # builds: it starts on them before the back is built (here the back waits for it to)
    n = 190_001
    y = red_noise(n, 1, seed=6)
    m = tau_grid(n, 1.0, "octave")
    assert allan_ci.noise_id_last_point(n + 1, 1) <= allan_parallel.front_cut(n)
    front_noise = threading.Event()
    real = allan_parallel.raw_noise_id

    def raw(ph: np.ndarray, mm: np.ndarray) -> np.ndarray:
        if mm.size and mm[0] == 1 and threading.current_thread() is not main:
            front_noise.set()
        return real(ph, mm)

    main = threading.current_thread()
    monkeypatch.setattr(allan_parallel, "raw_noise_id", raw)
    col = _SlowBack(y, 0, np.empty((1, n + 1)), lambda: _core.allan_phase_mean(y, 0))
    object.__setattr__(col, "front_noise", front_noise)
    out = np.empty(m.size)
    alpha, edf, _, _ = allan_parallel.axis_shared(col, m, 2, n, out)
    ref = serial(y, 1.0, "octave")
    np.testing.assert_array_equal(alpha, ref.alpha)
    np.testing.assert_array_equal(edf, ref.edf)
    np.testing.assert_array_equal(np.sqrt(out), ref.adev)


class _LateHelper(allan_parallel.Column):
    """A column whose helper reaches the front only after the caller has built the back."""

    builders: list[str]

    def build(self, mean: float, i0: int, i1: int, claim: Flag = None, done: Flag = None) -> bool:
        helper = threading.current_thread() is not threading.main_thread()
        if helper:
            time.sleep(0.2)
        built = super().build(mean, i0, i1, claim, done)
        if built:
            self.builders.append(f"{'helper' if helper else 'caller'} {i0}")
        return built


def test_a_helper_late_to_the_front_finds_it_built_by_the_caller() -> None:
    n = 190_001
    y = red_noise(n, 1, seed=8)
    m = tau_grid(n, 1.0, "dense")
    col = _LateHelper(y, 0, np.empty((1, n + 1)), lambda: _core.allan_phase_mean(y, 0))
    object.__setattr__(col, "builders", [])
    out = np.empty(m.size)
    alpha, edf, _, _ = allan_parallel.axis_shared(col, m, 5, n, out)
    assert col.builders == [f"caller {allan_parallel.front_cut(n)}", "caller 0"]
    ref = serial(y, 1.0, "dense")
    np.testing.assert_array_equal(alpha, ref.alpha)
    np.testing.assert_array_equal(edf, ref.edf)
    np.testing.assert_array_equal(np.sqrt(out), ref.adev)


def _dense_adev(y: np.ndarray) -> np.ndarray:
    return allan_deviation(y, 1.0, "dense").adev


def test_a_forked_child_starts_its_own_helper() -> None:
    # a process forked after a two-core call has no helper thread (threads do not survive a
    # fork) and may have inherited its lock held: without the at-fork reset the child's first
    # two-core call would wait for ever
    y = red_noise(190_001, 1, seed=4)
    want = _dense_adev(y)  # the helper thread exists now
    with multiprocessing.get_context("fork").Pool(1) as pool:
        got = pool.apply_async(_dense_adev, (y,)).get(timeout=120)
    np.testing.assert_array_equal(got, want)
