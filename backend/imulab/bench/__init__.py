"""Benchmarks behind ``imulab bench``: each module measures one part against its anchor.

Every module exposes ``run(quick: bool) -> list[BenchRow]`` and measures ours and the anchor in
the same run, so the ratio means something on a shared, noisy machine.
"""

from __future__ import annotations

import math
import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any


@dataclass(frozen=True)
class BenchRow:
    """One benchmark line.

    Attributes:
        name: what was measured, e.g. "oadev 10,000,000 samples, octave taus".
        ours_s: our median wall time in seconds (or the measured value when ``unit`` is not "s").
        anchor: the anchor's name, e.g. "allantools 2024.6 oadev"; "" when there is none.
        anchor_s: the anchor's median wall time in seconds (NaN when not measured).
        ratio: anchor_s / ours_s (how many times faster we are), NaN without an anchor.
        target: the goal in words, e.g. ">= 10x".
        ok: whether the goal is met.
        note: anything else worth printing (memory-bandwidth estimate, accuracy).
        unit: the unit of ours_s / anchor_s ("s" for times, "deg" for accuracy rows).
        quick_ok: the sanity bound ``imulab bench --quick --check`` judges (None: see
            :func:`quick_sane`); the headline ``target`` is for full runs on a quiet machine.
    """

    name: str
    ours_s: float
    anchor: str
    anchor_s: float
    ratio: float
    target: str
    ok: bool
    note: str = ""
    unit: str = "s"
    quick_ok: bool | None = None


def quick_sane(row: BenchRow) -> bool:
    """The quick run's sanity bound for a row, which a loaded 2-core machine still meets.

    ``row.quick_ok`` when the area set one. Otherwise: the row measured something (its value is
    finite, and so is the anchor's when an anchor is named), and a timed row whose headline is
    "at least N times the anchor" (target ">= ...x") is at least faster than the anchor
    (ratio > 1).
    """
    if row.quick_ok is not None:
        return row.quick_ok
    if not math.isfinite(row.ours_s):
        return False
    if row.anchor and not math.isfinite(row.anchor_s):
        return False
    if row.unit == "s" and row.target.startswith(">=") and row.target.rstrip().endswith("x"):
        return math.isfinite(row.ratio) and row.ratio > 1.0
    return True


def failed_goals(rows: list[BenchRow], quick: bool) -> list[BenchRow]:
    """The rows whose goal is not met: the sanity bound in a quick run, ``ok`` in a full one."""
    return [r for r in rows if not (quick_sane(r) if quick else r.ok)]


def status_kib(field: str) -> int:
    """A KiB field of this process's /proc/self/status ("VmRSS", "VmHWM"); 0 where it is
    missing (not Linux)."""
    try:
        lines = Path("/proc/self/status").read_text().splitlines()
    except OSError:
        return 0
    for line in lines:
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return 0


def median_time(fn: Callable[[], Any], repeats: int) -> float:
    """Median wall time in seconds of ``repeats`` calls of ``fn`` (no warm-up call)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)
