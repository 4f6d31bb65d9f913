"""The public Allan call on two cores: the helper thread's share (the short taus' noise
identification, the sums it claims) gives the same bits as one thread doing everything, on every
path (1-d, several axes, a busy helper, bad samples, calls from many threads at once)."""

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
    noise = allan_parallel.NOISE_POINT_COST * points + allan_parallel.EDF_TAU_COST
    half = noise.sum() / 2
    assert noise[:j].sum() >= half > noise[: j - 1].sum()  # the first j with the helper's half
    # short logs stay on one thread: the hand-off would cost more than it saves
    assert allan_parallel.noise_cut(1000, tau_grid(1000, 1.0, "octave")) is None
    assert allan_parallel.noise_cut(n, m) == j  # cached per grid, the same answer


def test_this_threads_identification_starts_at_an_identified_tau() -> None:
    # long taus with fewer than NOISE_ID_MIN_POINTS points take the alpha of the last tau
    # identified: that tau must be in the same share, whichever thread has it
    n = 190_001
    long_taus = np.arange(7_000, 90_000, 2_000)  # 28 .. 3 points each: none identified
    m = np.concatenate([[2, 4], long_taus])
    # the helper's half would end after m[1], the last identified tau: cut before it
    assert allan_parallel.noise_cut(n, m) == 1
    y = red_noise(n, 1, seed=5)
    got, want = allan_deviation(y, 1.0, m.astype(float)), serial(y, 1.0, m.astype(float))
    assert_same(got, want)
    assert (got.alpha[2:] == got.alpha[1]).all() and any("carried over" in t for t in got.notes)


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
    # the helper is woken before the phase is built and waits for it: a build that raises
    # must release it (and the call must not return before the helper is done)
    m = tau_grid(190_001, 1.0, "octave")
    phase, out = np.empty(190_002), np.empty(m.size)

    def build(early: np.ndarray, early_at: int) -> None:
        raise InputError("samples: row 7 is NaN")

    with pytest.raises(InputError, match="row 7"):
        allan_parallel.axis_shared(build, phase, m, 2, 190_001, out)
    assert allan_parallel._helper_pool().submit(lambda: 1).result(timeout=10) == 1  # free


def test_a_raise_after_the_build_waits_for_the_helper(monkeypatch: pytest.MonkeyPatch) -> None:
    # the caller fails after the phase is built (here: in its noise share) while the helper is
    # still at work on the caller's phase buffer: the call must not return before it is done
    m = tau_grid(190_001, 1.0, "octave")
    y = red_noise(190_001, 1, seed=9)
    phase, out = np.empty((1, 190_002)), np.empty(m.size)
    main = threading.current_thread()
    helper_started = threading.Event()
    helper_done: list[float] = []
    real = allan_parallel.noise_share

    def share(ph: np.ndarray, mm: np.ndarray, n: int, raw: np.ndarray | None = None) -> tuple:
        if threading.current_thread() is main:
            assert helper_started.wait(10)
            raise KeyboardInterrupt
        helper_started.set()
        time.sleep(0.2)
        result = real(ph, mm, n, raw)
        helper_done.append(time.perf_counter())
        return result

    def build(early: np.ndarray, early_at: int) -> None:
        _core.allan_phase(y, phase, column=0, early=early, early_at=early_at)

    monkeypatch.setattr(allan_parallel, "noise_share", share)
    with pytest.raises(KeyboardInterrupt):
        allan_parallel.axis_shared(build, phase[0], m, 2, 190_001, out)
    raised = time.perf_counter()
    assert helper_done and helper_done[0] <= raised  # the helper had finished


def test_the_early_flag_marks_the_points_built_and_changes_no_bit() -> None:
    y = red_noise(190_001, 3, seed=4)
    whole, parts = np.empty((1, 190_002)), np.empty((1, 190_002))
    _core.allan_phase(y, whole, column=1)
    early = np.zeros(1, dtype=np.int64)
    _core.allan_phase(y, parts, column=1, early=early, early_at=99_999)
    assert 99_999 <= early[0] < 190_001  # set before the last points were built
    assert early[0] % 1024 == 0  # the end of a group of sixteen blocks
    np.testing.assert_array_equal(parts, whole)
    unset = np.zeros(1, dtype=np.int64)
    _core.allan_phase(y, parts, column=1, early=unset, early_at=190_001)
    assert unset[0] == 0  # nothing built early: the whole phase is one range
    np.testing.assert_array_equal(parts, whole)
    with pytest.raises(ValueError, match="early"):
        _core.allan_phase(y, parts, early=early, early_at=5)  # every column: no flag
    with pytest.raises(ValueError, match="cursor"):
        _core.allan_phase(y, parts, column=0, early=np.zeros(2, np.int64), early_at=5)
    bad = y.copy()
    bad[150_000, 1] = np.nan
    failed = np.zeros(1, dtype=np.int64)
    with pytest.raises(ValueError, match="NaN"):
        _core.allan_phase(bad, parts, column=1, early=failed, early_at=99_999)
    assert failed[0] == 0  # pass 1 finds it before any point is built


def test_the_helper_identifies_its_first_tau_while_the_phase_is_built(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # m = 1 reads the first NOISE_ID_MAX_POINTS phase points, about half of 190,001: the
    # helper starts on them before the build returns (here the build waits for it to)
    n = 190_001
    y = red_noise(n, 1, seed=6)
    m = tau_grid(n, 1.0, "octave")
    phase, out = np.empty((1, n + 1)), np.empty(m.size)
    first_tau_started = threading.Event()
    real = allan_parallel.raw_noise_id

    def raw(ph: np.ndarray, mm: np.ndarray) -> np.ndarray:
        if mm.size == 1 and mm[0] == 1 and threading.current_thread() is not main:
            first_tau_started.set()
        return real(ph, mm)

    def build(early: np.ndarray, early_at: int) -> None:
        assert early_at == allan_ci.NOISE_ID_MAX_POINTS - 1
        _core.allan_phase(y, phase, column=0, early=early, early_at=early_at)
        assert first_tau_started.wait(10)  # before the ready flag is set

    main = threading.current_thread()
    monkeypatch.setattr(allan_parallel, "raw_noise_id", raw)
    shares = allan_parallel.axis_shared(build, phase[0], m, 2, n, out)
    ref = serial(y, 1.0, "octave")
    np.testing.assert_array_equal(np.concatenate([s[0] for s in shares]), ref.alpha)
    np.testing.assert_array_equal(np.concatenate([s[1] for s in shares]), ref.edf)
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
