"""Two cores for one Allan call (:func:`imulab.core.allan.allan_deviation`): the phase of an
axis built in two ranges at once, the noise identification cut in two between the caller and
one helper thread, the edf and bounds on the helper while the caller sums, and the sums claimed
a few taus at a time by whichever thread is free (csrc/python/bind_allan.c). The same C code on
disjoint parts: the bits of one thread doing all.
"""

from __future__ import annotations

import functools
import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, wait
from dataclasses import dataclass

import numpy as np

from imulab import _core
from imulab.core.allan_ci import (
    NOISE_ID_MAX_POINTS,
    NOISE_ID_MIN_POINTS,
    carry_over,
    chi2_factors,
    edf_c,
    noise_id_last_point,
    raw_noise_id,
)
from imulab.cpus import usable_cpus

#: Time of one second difference of the kernel, ns (190,001 samples, 17 octave taus).
KERNEL_NS = 0.13
#: Work of one axis (in second differences of the kernel) from which a call uses a second core:
#: about 0.5 ms; below it the hand-off would not pay.
PARALLEL_MIN_WORK = 4e6
#: Cost of one tau's edf and bounds factors, in second differences (17,000 to 30,000 measured
#: alone on 190,001 samples): with the sums and the identification's points
#: (:func:`point_cost`), what decides whether a call is worth two cores.
EDF_TAU_COST = 27_000.0

_helper: ThreadPoolExecutor | None = None
helper_free = threading.Lock()  # held while the helper thread runs a call's share (see fork)


_cores: int | None = None


def cores() -> int:
    """CPUs this process may use (:func:`imulab.cpus.usable_cpus`: the affinity mask capped by
    a container's CPU quota), asked once: it costs ~3 us a call; a fork asks again."""
    global _cores
    if _cores is None:
        _cores = usable_cpus()
    return _cores


#: Grids of at most this many taus have their plan cached (the key is the grid's bytes; an
#: all-tau grid, up to 500,000 taus, is planned afresh).
PLAN_CACHE_TAUS = 4096


#: Share of the samples in the front range: the helper builds [0, cut) while this thread adds
#: up the running total of [0, cut) (imu_allan_phase_carry, ~0.4 of a build's cost a sample)
#: and builds [cut, n); both would end together at cut = n / (2 - 0.4), but the helper starts
#: ~15 us later and this thread waits for the front. 0.55 was the fastest of 0.5, 0.55, 0.6 and
#: 0.625 (190,001 samples, octave and dense, alternated in one process: 1 to 3 % ahead of 0.6).
FRONT_SHARE = 0.55


def front_cut(n: int) -> int:
    """Where the phase of n samples is cut for two threads: FRONT_SHARE of it, on a group
    boundary (imu_allan_phase_range's ranges start on multiples of 1,024 samples)."""
    group = 1024
    return int(n * FRONT_SHARE) // group * group


def point_cost(m: np.ndarray) -> np.ndarray:
    """Cost of one decimated point of the noise identification at the cluster sizes m (n_tau,),
    in second differences of the kernel: 0.9 ns at m = 1 (the phase read in place), 1.0 +
    0.27 log2(m) ns gathered (more cache lines a point), at most 2.2 ns (a line a point), as
    measured on 190,001 samples."""
    ns = np.where(m == 1, 0.9, np.minimum(1.0 + 0.27 * np.log2(np.maximum(m, 1)), 2.2))
    return np.asarray(ns / KERNEL_NS)


def _tau_costs(n: int, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per tau (n_tau,): the sums' work (second differences), the identification's (its
    points) and the edf's and bounds', in the same unit."""
    sums = (n - 2 * m + 1).astype(np.float64)
    points = np.minimum(-(-(n + 1) // m), NOISE_ID_MAX_POINTS).astype(np.float64)
    points[points < NOISE_ID_MIN_POINTS] = 0.0  # not identified: its alpha is carried over
    return sums, point_cost(m) * points, np.full(m.size, EDF_TAU_COST)


def plan(n: int, m: np.ndarray) -> int | None:
    """Where the taus m (n_tau,) int64 on n samples are cut for two cores: the helper
    identifies the noise of m[:j], this thread that of m[j:] (as near half the points' cost
    each as the taus allow); the helper then finds the edf and bounds of every tau while this
    thread sums, and the sums are claimed a few taus at a time by whichever thread is free
    (:func:`axis_shared`). None when one core is enough (short logs: the hand-off would cost
    more than it saves).
    """
    sums, noise, edf = _tau_costs(n, m)
    if float(sums.sum() + noise.sum() + edf.sum()) < PARALLEL_MIN_WORK or front_cut(n) == 0:
        return None  # (no front to build beside the back below 1,862 samples)
    helper = np.concatenate(([0.0], np.cumsum(noise)))  # the helper's points with j = 0 .. n_tau
    return int(np.argmin(np.abs(2.0 * helper - helper[-1])))  # the nearest to half each


@functools.lru_cache(maxsize=64)
def _cached_plan(n: int, m_bytes: bytes) -> int | None:
    return plan(n, np.frombuffer(m_bytes, dtype=np.int64))


def noise_cut(n: int, m: np.ndarray) -> int | None:
    """:func:`plan` of the cluster sizes m (n_tau,) int64 (cached per grid up to
    PLAN_CACHE_TAUS taus); None on one CPU."""
    if cores() < 2:
        return None
    m64 = np.ascontiguousarray(m, dtype=np.int64)
    return _cached_plan(n, m64.tobytes()) if m64.size <= PLAN_CACHE_TAUS else plan(n, m64)


def noise_share(
    phase: np.ndarray, m: np.ndarray, n: int, raw: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """alpha, edf (n_tau,), the bounds' :func:`~imulab.core.allan_ci.chi2_factors` (2, n_tau)
    and the notes of the taus m (n_tau,), from the phase (n + 1,); raw: the
    :func:`~imulab.core.allan_ci.raw_noise_id` of m, when already known."""
    alpha, notes = carry_over(raw_noise_id(phase, m) if raw is None else raw)
    edf = edf_c(alpha, m, n + 1)
    return alpha, edf, chi2_factors(edf), notes


#: Values of the build's flags: done / failed (flag_wait waits for either; 0 is "not yet").
PHASE_BUILT, BUILD_FAILED = 1, -1
#: The flags of one axis, indices into a (7,) int64 array: the mean is known (its value in a
#: (1,) float64 beside it), the front range [0, cut) is claimed (by the first thread to turn it
#: from 0), the front is built, the back [cut, n) is built, the caller's raw alphas are known,
#: the helper's sums are written (the caller waits for that spinning, not for the helper's
#: return: a wake-up from sleep costs 0.03 to 0.2 ms on a VM), and the sums' cursor. One
#: ``flag_set_all(flags, BUILD_FAILED)`` stops everything: every wait ends, no range or tau is
#: left to claim (a cursor of -1 holds no range).
MEAN, FRONT_CLAIMED, FRONT, BACK, RAW, DONE, CURSOR = FLAGS = range(7)
Share = tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]


@dataclass(frozen=True)
class Column:
    """Column c of the rate samples y ((n,) or (n, k) float64) and its phase buffer phase
    (1, n + 1) float64; checked_mean() is the phase build's pass 1 (the column's mean, or the
    InputError naming a bad sample)."""

    y: np.ndarray
    c: int
    phase: np.ndarray
    checked_mean: Callable[[], float]

    def build(
        self,
        mean: float,
        i0: int,
        i1: int,
        claim: np.ndarray | None = None,
        done: np.ndarray | None = None,
    ) -> bool:
        """The phase points of the samples [i0, i1) (:func:`imulab._core.allan_phase_range`);
        with claim, only if this thread claims the range first (False: another did); done set
        (in C, before the GIL is taken back) once they are written."""
        return bool(_core.allan_phase_range(self.y, self.phase, self.c, mean, i0, i1, claim, done))


def _flag(flags: np.ndarray, which: int) -> np.ndarray:
    return flags[which : which + 1]


def _helper_share(
    col: Column,
    flags: np.ndarray,
    mean: np.ndarray,
    m: np.ndarray,
    mf: np.ndarray,
    j: int,
    n: int,
    out_avar: np.ndarray,
    cursor: np.ndarray,
    box: list,
) -> Share | None:
    """The helper's work on one axis (None if the phase's build failed): the front of the phase
    (unless the caller is found building it) and at once the noise of the taus of m[:j] that
    read only the front, then, once the back is built too, that of the rest of m[:j]; then,
    with the caller's raw alphas of m[j:] (put in box), the :func:`noise_share` of every tau
    (all the Python of the call's middle here, while the caller sums in C); then the sums of
    the longest taus still unclaimed in cursor, into out_avar (n_tau,), flags[DONE] set when
    they are written (BUILD_FAILED when anything failed: the caller waits for it); mf is m as
    float64."""
    try:
        raw = _helper_noise(col, flags, mean, m, j, n)
        if raw is None or _core.flag_wait(_flag(flags, RAW)) == BUILD_FAILED:
            return None
        share = noise_share(col.phase[0], m, n, np.concatenate((raw, box[0])))
        box.append(share)
        _core.allan_from_phase_shared(col.phase[0], mf, out_avar, cursor, True, _flag(flags, DONE))
        return share
    except BaseException:
        _core.flag_set(_flag(flags, DONE), BUILD_FAILED)
        raise


def _helper_noise(
    col: Column, flags: np.ndarray, mean: np.ndarray, m: np.ndarray, j: int, n: int
) -> np.ndarray | None:
    """The helper's part of the build and the raw alphas of m[:j] (:func:`_helper_share`)."""
    cut = front_cut(n)
    head = 0  # the leading taus that read only the front (found while the caller finds the mean)
    while head < j and noise_id_last_point(n + 1, int(m[head])) <= cut:
        head += 1
    if _core.flag_wait(_flag(flags, MEAN)) == BUILD_FAILED:
        return None
    try:
        front = col.build(
            float(mean[0]), 0, cut, claim=_flag(flags, FRONT_CLAIMED), done=_flag(flags, FRONT)
        )
    except BaseException:
        _core.flag_set(_flag(flags, FRONT), BUILD_FAILED)  # the caller waits for it
        raise
    if not front:  # the caller built it, after the back: every point is there
        if _core.flag_wait(_flag(flags, FRONT)) == BUILD_FAILED:
            return None
        head = 0
    first = raw_noise_id(col.phase[0], m[:head])
    if _core.flag_wait(_flag(flags, BACK)) == BUILD_FAILED:
        return None
    return np.concatenate((first, raw_noise_id(col.phase[0], m[head:j])))


def _build_back(col: Column, flags: np.ndarray, mean: np.ndarray, n: int) -> bool:
    """This thread's part of the build: the mean (handed to the helper), the back of the phase,
    and the front too if the helper has not claimed it yet (else wait until it is built);
    False if the helper failed to build it."""
    mean[0] = col.checked_mean()
    _core.flag_set(_flag(flags, MEAN), PHASE_BUILT)
    cut = front_cut(n)
    col.build(float(mean[0]), cut, n)
    _core.flag_set(_flag(flags, BACK), PHASE_BUILT)
    col.build(float(mean[0]), 0, cut, claim=_flag(flags, FRONT_CLAIMED), done=_flag(flags, FRONT))
    return bool(_core.flag_wait(_flag(flags, FRONT)) == PHASE_BUILT)


def axis_shared(col: Column, m: np.ndarray, j: int, n: int, out_avar: np.ndarray) -> Share:
    """One axis on two threads: the phase of col (n + 1,) built in two ranges at once, then
    AVAR (n_tau,) into out_avar; returns the :func:`noise_share` of m. The helper is woken
    first, so its wake-up (0.03 to 0.2 ms on a VM) passes while this thread finds the mean; it
    builds the front of the phase and identifies the noise of the taus that read only the front
    (m = 1, the largest part) while this thread builds the back; then each identifies its part
    (the helper m[:j], this thread m[j:]), the helper turns the alphas into edf and bounds while
    this thread sums, and both claim the sums (this one the shortest taus left, the helper the
    longest). A helper late to the front finds it built by this thread. Whatever is raised
    here (a bad sample, KeyboardInterrupt), the helper is released and waited for before it
    propagates: it reads the caller's phase buffer."""
    mf = m.astype(np.float64)
    flags, mean = np.zeros(len(FLAGS), dtype=np.int64), np.zeros(1)
    flags[CURSOR] = m.size << 32  # unclaimed taus: front 0, back m.size
    cursor = _flag(flags, CURSOR)
    box: list = []  # the caller's raw alphas of m[j:], then the helper's noise share of m
    future: Future[Share | None] | None = None
    try:
        future = _helper_pool().submit(
            _helper_share, col, flags, mean, m, mf, j, n, out_avar, cursor, box
        )
        if not _build_back(col, flags, mean, n):
            future.result()  # raises what stopped the helper
            raise RuntimeError("the helper thread failed to build its part of the phase")
        box.append(raw_noise_id(col.phase[0], m[j:]))
        _core.flag_set(_flag(flags, RAW), PHASE_BUILT)
        _core.allan_from_phase_shared(col.phase[0], mf, out_avar, cursor, False)
        if _core.flag_wait(_flag(flags, DONE)) != PHASE_BUILT:
            future.result()  # raises what stopped the helper
            raise RuntimeError("the helper thread failed")
        return box[1]  # the helper's noise_share of m, put there before its sums
    except BaseException:
        _core.flag_set_all(flags, BUILD_FAILED)  # the helper stops at its next step
        if future is not None:
            _wait_through_interrupts(future)
        raise


def _wait_through_interrupts(future: Future[Share | None]) -> None:
    """Wait for the helper's task even if interrupted again: until it returns it may still be
    writing into the caller's buffers (its current C call at most, once the flags are
    failed)."""
    while True:
        try:
            wait([future])
            return
        except BaseException:  # a second Ctrl-C: the buffers come first
            continue


def _forget_helper() -> None:
    """In a forked child: the parent's helper thread is not there, and the lock may have been
    held by a thread that is gone; start afresh."""
    global _helper, helper_free, _cores
    _helper = None
    _cores = None
    helper_free = threading.Lock()


os.register_at_fork(after_in_child=_forget_helper)


def _helper_pool() -> ThreadPoolExecutor:
    """The one helper thread, started on first use."""
    global _helper
    if _helper is None:
        _helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="imulab-allan")
    return _helper
