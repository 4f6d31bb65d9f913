"""Two cores for one Allan call (:func:`imulab.core.allan.allan_deviation`): the noise
identification of an axis cut in halves between the caller and one helper thread, the sums then
claimed four taus at a time by whichever thread is free (csrc/python/bind_allan.c,
``allan_from_phase_shared``). The same C code on disjoint taus: the bits of one thread doing all.
"""

from __future__ import annotations

import functools
import os
import threading
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor, wait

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

#: Work of one axis (in second differences of the kernel, ~0.2 ns each) from which a call uses a
#: second core: about 1 ms; below it the hand-off would not pay.
PARALLEL_MIN_WORK = 4e6
#: Cost of one decimated point of the noise identification and of one tau's edf and bounds
#: factors, in second differences of the kernel (~9 to 12 and 17,000 to 30,000 measured alone
#: on 190,001 samples; more beside the sums): what halves the identification between the two
#: threads and decides whether a call is worth two.
NOISE_POINT_COST = 14.0
EDF_TAU_COST = 27_000.0

_helper: ThreadPoolExecutor | None = None
helper_free = threading.Lock()  # held while the helper thread runs a call's share (see fork)


def cores() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


#: Grids of at most this many taus have their plan cached (the key is the grid's bytes; an
#: all-tau grid, up to 500,000 taus, is planned afresh).
PLAN_CACHE_TAUS = 4096


def _tau_costs(n: int, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Per tau (n_tau,): the sums' work (second differences), the noise share's work (points
    identified, edf and bounds factors, in the same unit) and how many taus lead with enough
    points to be identified (with m increasing, the rest take their alpha from the last of
    those)."""
    sums = (n - 2 * m + 1).astype(np.float64)
    points = np.minimum(-(-(n + 1) // m), NOISE_ID_MAX_POINTS)
    noise = NOISE_POINT_COST * points.astype(np.float64) + EDF_TAU_COST
    ok = points >= NOISE_ID_MIN_POINTS
    return sums, noise, m.size if ok.all() else int(np.argmin(ok))


def plan(n: int, m: np.ndarray) -> int | None:
    """Where the taus m (n_tau,) int64 on n samples are cut for two cores: the helper
    identifies the noise of m[:j], this thread that of m[j:] (about half the work each, the
    cut within the leading identified taus, so each share starts at an identified tau and
    carries its own alphas over); the sums are then claimed four taus at a time by whichever
    thread is free (:func:`axis_shared`). None when one core is enough (short logs: the
    hand-off would cost more than it saves).
    """
    sums, noise, identified = _tau_costs(n, m)
    half = 0.5 * float(noise.sum())
    if float(sums.sum()) + 2.0 * half < PARALLEL_MIN_WORK:
        return None
    if identified < 2:  # no identified tau to start this thread's share: the helper's all
        return m.size
    j = int(np.searchsorted(np.cumsum(noise), half)) + 1  # first j with the helper's >= half
    return min(j, identified - 1)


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


#: Values of the ready flag: the phase is built / its build failed (flag_wait waits for
#: either; 0 is "not yet"). The early flag holds the index of the last phase point built (or
#: BUILD_FAILED).
PHASE_BUILT, BUILD_FAILED = 1, -1

Share = tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]


def _helper_share(
    flags: tuple[np.ndarray, np.ndarray],
    phase: np.ndarray,
    m: np.ndarray,
    mf: np.ndarray,
    j: int,
    n: int,
    out_avar: np.ndarray,
    cursor: np.ndarray,
) -> Share | None:
    """The helper's share of one axis (None if the phase's build failed): :func:`noise_share`
    of m[:j], its first tau identified as soon as the early flag says the points it reads are
    built (while the rest of the phase is), the others once the ready flag says all are; then
    the sums of the longest taus still unclaimed in cursor, into out_avar (n_tau,); mf is m as
    float64."""
    early, ready = flags
    built = _core.flag_wait(early)
    if built == BUILD_FAILED:
        return None
    head = 1 if built >= noise_id_last_point(n + 1, int(m[0])) else 0
    first = raw_noise_id(phase, m[:head])
    if _core.flag_wait(ready) == BUILD_FAILED:
        return None
    raw = np.concatenate((first, raw_noise_id(phase, m[head:j])))
    share = noise_share(phase, m[:j], n, raw)
    _core.allan_from_phase_shared(phase, mf, out_avar, cursor, True)
    return share


def axis_shared(
    build: Callable[[np.ndarray, int], None],
    phase: np.ndarray,
    m: np.ndarray,
    j: int,
    n: int,
    out_avar: np.ndarray,
) -> list[Share]:
    """One axis on two threads: build(early, early_at) writes its phase (n + 1,) into phase
    (setting the early flag once the points up to early_at are), then AVAR (n_tau,) goes into
    out_avar; returns the noise shares of m[:j] and m[j:] (:func:`noise_share`; empty ones left
    out). The helper is woken first, so its wake-up (0.1 to 0.2 ms on a VM) passes while the
    phase is built, and waits for it spinning; it identifies its first tau from the points
    built early (the first NOISE_ID_MAX_POINTS of m = 1 are half of a 190,001-sample phase),
    then each thread identifies its share and claims the sums (this one the shortest taus
    left, the helper the longest). Whatever is raised here (a bad sample, KeyboardInterrupt),
    the helper is released and waited for before it propagates: it reads the caller's phase
    buffer."""
    mf = m.astype(np.float64)
    early, ready = np.zeros(1, dtype=np.int64), np.zeros(1, dtype=np.int64)
    cursor = np.array([m.size << 32], dtype=np.int64)  # unclaimed taus: front 0, back m.size
    future: Future[Share | None] | None = None
    try:
        future = _helper_pool().submit(
            _helper_share, (early, ready), phase, m, mf, j, n, out_avar, cursor
        )
        build(early, max(1, noise_id_last_point(n + 1, int(m[0]))))
        _core.flag_set(early, n)  # every point (the build may not have set it early)
        _core.flag_set(ready, PHASE_BUILT)
        mine = noise_share(phase, m[j:], n) if j < m.size else None
        _core.allan_from_phase_shared(phase, mf, out_avar, cursor, False)
        theirs = future.result()
    except BaseException:
        for flag in (early, ready):
            _core.flag_set(flag, BUILD_FAILED)  # a helper still waiting gives up
        _core.flag_set(cursor, 0)  # one summing claims no more taus
        if future is not None:
            wait([future])
        raise
    return [share for share in (theirs, mine) if share is not None and share[0].size > 0]


def _forget_helper() -> None:
    """In a forked child: the parent's helper thread is not there, and the lock may have been
    held by a thread that is gone; start afresh."""
    global _helper, helper_free
    _helper = None
    helper_free = threading.Lock()


os.register_at_fork(after_in_child=_forget_helper)


def _helper_pool() -> ThreadPoolExecutor:
    """The one helper thread, started on first use."""
    global _helper
    if _helper is None:
        _helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="imulab-allan")
    return _helper
