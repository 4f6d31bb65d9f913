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
from concurrent.futures import ThreadPoolExecutor, wait

import numpy as np

from imulab import _core
from imulab.core.allan_ci import (
    NOISE_ID_MAX_POINTS,
    NOISE_ID_MIN_POINTS,
    chi2_factors,
    edf_c,
    identify_noise_c,
)

#: Work of one axis (in second differences, KERNEL_COST each) from which a call uses a second
#: core: about 1 ms of the kernel; below it the hand-off (~50 us) would not pay.
PARALLEL_MIN_WORK = 4e6
#: Cost of one decimated point of the noise identification and of one tau's edf and bounds
#: factors, in second differences of the kernel (~9 to 12 and 17,000 to 30,000 measured alone
#: on 190,001 samples; more beside the sums): what halves the identification between the two
#: threads and decides whether a call is worth two.
NOISE_POINT_COST = 14.0
EDF_TAU_COST = 27_000.0

_helper: ThreadPoolExecutor | None = None
helper_free = threading.Lock()  # held while the helper thread runs a call's share


def cores() -> int:
    """CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _tau_costs(n: int, m: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """Per tau (n_tau,): the sums' work (second differences), the noise share's work (points
    identified, edf and bounds factors, in the same unit) and how many taus lead with enough
    points to be identified (the others take their alpha from the last of those)."""
    sums = (n - 2 * m + 1).astype(np.float64)
    points = np.minimum(-(-(n + 1) // m), NOISE_ID_MAX_POINTS)
    noise = NOISE_POINT_COST * points.astype(np.float64) + EDF_TAU_COST
    return sums, noise, int(np.count_nonzero(points >= NOISE_ID_MIN_POINTS))


@functools.lru_cache(maxsize=64)
def plan(n: int, m_bytes: bytes) -> int | None:
    """Where the taus (int64 bytes of m) on n samples are cut for two cores: the helper
    identifies the noise of m[:j], this thread that of m[j:] (about half the work each, this
    share starting at an identified tau so each carries its own alphas over); the sums are then
    claimed four taus at a time by whichever thread is free (:func:`axis_shared`). None when
    one core is enough (short logs: the hand-off would cost more than it saves).
    """
    m = np.frombuffer(m_bytes, dtype=np.int64)
    sums, noise, identifiable = _tau_costs(n, m)
    half = 0.5 * float(noise.sum())
    if float(sums.sum()) + 2.0 * half < PARALLEL_MIN_WORK:
        return None
    if identifiable < 2:  # no identified tau to start this thread's share: the helper's all
        return m.size
    j = int(np.searchsorted(np.cumsum(noise), half)) + 1  # first j with the helper's >= half
    return min(j, identifiable - 1)


def noise_cut(n: int, m: np.ndarray) -> int | None:
    """:func:`plan` of the cluster sizes m (n_tau,) int64 (cached per grid); None on one CPU."""
    if cores() < 2:
        return None
    return plan(n, np.ascontiguousarray(m, dtype=np.int64).tobytes())


def noise_share(
    phase: np.ndarray, m: np.ndarray, n: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]:
    """alpha, edf (n_tau,), the bounds' :func:`~imulab.core.allan_ci.chi2_factors` (2, n_tau)
    and the notes of the taus m (n_tau,), from the phase (n + 1,)."""
    alpha, notes = identify_noise_c(phase, m)
    edf = edf_c(alpha, m, n + 1)
    return alpha, edf, chi2_factors(edf), notes


def _helper_share(
    ready: np.ndarray,
    phase: np.ndarray,
    m: np.ndarray,
    j: int,
    n: int,
    out_avar: np.ndarray,
    cursor: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, list[str]] | None:
    """The helper's share of one axis, once ready says the phase is built (None if the build
    failed): :func:`noise_share` of m[:j], then the sums of the longest taus still unclaimed
    in cursor, into out_avar (n_tau,)."""
    if _core.flag_wait(ready) < 0:
        return None
    share = noise_share(phase, m[:j], n)
    _core.allan_from_phase_shared(phase, m.astype(np.float64), out_avar, cursor, True)
    return share


def axis_shared(
    build: Callable[[], None],
    phase: np.ndarray,
    m: np.ndarray,
    j: int,
    n: int,
    out_avar: np.ndarray,
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, list[str]]]:
    """One axis on two threads: build() writes its phase (n + 1,) into phase, then AVAR
    (n_tau,) goes into out_avar; returns the noise shares of m[:j] and m[j:]
    (:func:`noise_share`; empty ones left out). The helper is woken first, so its wake-up
    (0.1 to 0.2 ms on a VM) passes while the phase is built, and waits for it spinning; then
    each thread identifies its share and claims the sums (this one the shortest taus left, the
    helper the longest)."""
    ready = np.zeros(1, dtype=np.int64)  # 1: the phase is built; -1: its build failed
    cursor = np.array([m.size << 32], dtype=np.int64)  # unclaimed taus: front 0, back m.size
    future = _helper_pool().submit(_helper_share, ready, phase, m, j, n, out_avar, cursor)
    try:
        build()
        _core.flag_set(ready, 1)
        mine = noise_share(phase, m[j:], n) if j < m.size else None
        _core.allan_from_phase_shared(phase, m.astype(np.float64), out_avar, cursor, False)
    except BaseException:
        _core.flag_set(ready, -1)  # a helper still waiting gives up
        wait([future])  # the helper reads the caller's phase buffer: let it finish first
        raise
    theirs = future.result()
    return [share for share in (theirs, mine) if share is not None and share[0].size > 0]


def _helper_pool() -> ThreadPoolExecutor:
    """The one helper thread, started on first use."""
    global _helper
    if _helper is None:
        _helper = ThreadPoolExecutor(max_workers=1, thread_name_prefix="imulab-allan")
    return _helper
