"""Allan deviation benchmark: ours against allantools.oadev in the same run, and memory.

Rows (best of a few repeats for ours and the anchor alike: on a loaded shared machine the noise
only adds time, so the minimum is the stable estimate; white noise input):
- the public ``allan_deviation`` (validation, C OADEV, lag-1 ACF noise identification, Greenhall
  edf and the 68.3 % chi-squared bounds) against ``allantools.oadev`` (``data_type="freq"``, the
  same cluster sizes, no confidence intervals) on 190,001 and 10,000,000 samples (quick:
  1,000,000), octave and dense taus: target >= 10x (quick runs: >= 5x, and >= 2x on 190,001
  samples, as regression guards that hold on a loaded machine); timed with glibc keeping freed
  memory (:func:`freed_memory_kept`: page faults would otherwise time the anchor's temporaries);
- the C kernel alone (cache-blocked variant, caller-owned phase, one thread) against the same
  anchor (informational: what the public call adds to it), and against the memory-streaming
  floor: a numpy sum of the array, timed alternately with the
  kernel, gives the read bandwidth, the bytes the blocked algorithm must move over it is the
  floor (10,000,000 samples, octave taus, in quick runs too: smaller arrays sit in cache):
  target within 1.5x (quick: 2x);
- (not quick) allantools on 190,001 samples in a fresh process with glibc's defaults beside
  the speed rows' anchor: the share of its time that page faults would be (informational);
- ``imulab allan FILE.parquet`` on a single-channel Parquet log of 100,000,000 samples (quick:
  2,000,000), peak RSS of the process measured by scripts/peak_rss.py (wait4's ru_maxrss; from
  an installed wheel, without the script, the same wait4 measurement inline): target
  <= 1 GB (quick: <= 600 MB); the quick row also checks the streamed ADEV equals the in-memory
  one bit for bit.
"""

from __future__ import annotations

import contextlib
import ctypes
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

import imulab
from imulab import _core
from imulab.bench import BenchRow, status_kib
from imulab.core.allan import allan_deviation, tau_grid
from imulab.core.allan_stream import stream_ring_bytes

#: Indices per cache block of the blocked variant (IMU_ALLAN_SUM_BLOCK in csrc/allan.h).
BLOCK = 2048
#: scripts/peak_rss.py of the source tree (the benches run from a checkout).
PEAK_RSS = Path(__file__).resolve().parents[3] / "scripts" / "peak_rss.py"
#: Parquet rows per row group of the generated log.
ROW_GROUP = 1 << 20


def best_time(fn: Callable[[], Any], repeats: int) -> float:
    """Shortest wall time in seconds of ``repeats`` calls of ``fn`` (no warm-up call)."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def streamed_bytes(n: int, m: np.ndarray) -> int:
    """Bytes the blocked variant must move: the phase build (two reads of y, one write of X)
    plus, in the AVAR pass, one read of X per distinct window offset o in {m, 2m} with
    o >= BLOCK (offsets below the block size fall in the block already in cache), each over
    the k range of the taus that use it, plus the base window."""
    build = 8 * (2 * n + (n + 1))
    lengths: dict[int, int] = {}
    for mj in m.astype(np.int64):
        terms = n - 2 * int(mj) + 1
        for off in (int(mj), 2 * int(mj)):
            if off >= BLOCK:
                lengths[off] = max(lengths.get(off, 0), terms)
    base = n - 1  # the m = 1 range
    return build + 8 * (base + sum(lengths.values()))


def _kernel_and_floor(
    kernel: Callable[[], Any], y: np.ndarray, repeats: int
) -> tuple[float, float]:
    """Best kernel time and best numpy-sum read bandwidth (bytes/s) of y, the two measured
    alternately so a load burst on the shared machine hits both alike."""
    t_kernel, t_sum = math.inf, math.inf
    float(y.sum())
    for _ in range(repeats):
        t_kernel = min(t_kernel, best_time(kernel, 1))
        t_sum = min(t_sum, best_time(lambda: float(y.sum()), 1))
    return t_kernel, y.nbytes / t_sum


def _timed_alternately(
    ours: Callable[[], Any], theirs: Callable[[], Any], repeats: int, anchor_repeats: int
) -> tuple[float, float]:
    """Best times (s) of ``ours`` and ``theirs`` from ``anchor_repeats`` alternating rounds, each
    of about repeats / anchor_repeats calls of ours and one of theirs: a change of the shared
    machine's speed during the run hits both alike (one block of ours, then one of theirs, let
    the ratio of the dense 190,001-sample row swing from 6.5x to 8x between runs)."""
    per_round = max(1, -(-repeats // anchor_repeats))
    t_ours = t_theirs = math.inf
    for _ in range(anchor_repeats):
        t_ours = min(t_ours, best_time(ours, per_round))
        t_theirs = min(t_theirs, best_time(theirs, 1))
    return t_ours, t_theirs


def _speed_rows(
    n: int, taus: str, repeats: int, anchor_repeats: int, quick: bool, kept: bool
) -> list[BenchRow]:
    import allantools

    y = np.random.default_rng(0).standard_normal(n)
    m = tau_grid(n, 1.0, taus)
    mf = m.astype(np.float64)
    out = np.empty(m.size)
    phase = np.zeros((1, n + 1))  # caller-owned, touched once: no page faults in the timing

    def kernel() -> None:
        _core.allan_overlapping(y, mf, out, None, blocked=True, out_phase=phase)

    def public() -> Any:
        return allan_deviation(y, 1.0, taus)

    def theirs() -> Any:
        return allantools.oadev(y, rate=1.0, data_type="freq", taus=mf)

    kernel()
    t_kernel = best_time(kernel, repeats)
    res = public()
    ref = theirs()
    t_public, t_anchor = _timed_alternately(public, theirs, repeats, anchor_repeats)
    k = min(len(ref[1]), m.size)
    rel = float(np.max(np.abs(res.adev[:k] / ref[1][:k] - 1.0)))
    anchor = f"allantools {allantools.__version__} oadev"
    label = f"{n:,} samples, {taus} taus ({m.size})"
    # quick runs (the CI's --check on a loaded machine) guard against regressions: >= 5x, and
    # >= 2x on 190,001 samples, where both grids miss the 10x target against an anchor whose
    # freed memory is kept (octave 4 to 6x, dense 7 to 11x from run to run;
    # docs/notes-stream.md)
    goal = 10.0 if not quick else (2.0 if n < 1_000_000 else 5.0)
    rows = [
        BenchRow(
            name=f"allan_deviation + CI, {label}",
            ours_s=t_public,
            anchor=anchor,
            anchor_s=t_anchor,
            ratio=t_anchor / t_public,
            target=f">= {goal:g}x",
            ok=t_anchor / t_public >= goal,
            note=f"noise id, edf, bounds; kernel {t_kernel * 1e3:.2f} ms; "
            f"anchor's freed memory {'kept' if kept else 'NOT kept (page faults time it)'}; "
            f"max |ours/allantools - 1| = {rel:.1e}",
        ),
        BenchRow(
            name=f"C kernel, {label}",
            ours_s=t_kernel,
            anchor=anchor,
            anchor_s=t_anchor,
            ratio=t_anchor / t_kernel,
            target="-",
            ok=True,
            note="cache-blocked, caller-owned phase, one thread; informational (the targets are "
            "the public call's and the kernel's against the memory floor)",
        ),
    ]
    return rows


def _floor_row(n: int, repeats: int, quick: bool) -> BenchRow:
    """The blocked kernel on n samples (octave taus) against the memory-streaming floor."""
    y = np.random.default_rng(0).standard_normal(n)
    m = tau_grid(n, 1.0, "octave")
    mf = m.astype(np.float64)
    out = np.empty(m.size)
    phase = np.zeros((1, n + 1))

    def kernel() -> None:
        _core.allan_overlapping(y, mf, out, None, blocked=True, out_phase=phase)

    kernel()
    t_kernel, bw = _kernel_and_floor(kernel, y, repeats)
    nbytes = streamed_bytes(n, m)
    t_floor = nbytes / bw
    limit = 2.0 if quick else 1.5
    return BenchRow(
        name=f"C kernel vs memory floor, {n:,} samples, octave taus ({m.size})",
        ours_s=t_kernel,
        anchor="streaming floor",
        anchor_s=t_floor,
        ratio=t_floor / t_kernel,
        target=f"<= {limit:g}x floor",
        ok=t_kernel <= limit * t_floor,
        note=f"{nbytes / 1e9:.2f} GB at numpy-sum {bw / 1e9:.1f} GB/s (timed alternately); "
        f"ours / floor = {t_kernel / t_floor:.2f}",
    )


def write_log(path: Path, n: int, rate: float) -> None:
    """A single-channel (gyr_x) Parquet log of n white-noise samples, written row group by row
    group (the bench's own memory stays small), the rate in the schema metadata."""
    schema = pa.schema([("gyr_x", pa.float64())]).with_metadata({"rate": str(rate)})
    rng = np.random.default_rng(1)
    with pq.ParquetWriter(path, schema, compression="none") as writer:
        for i in range(0, n, ROW_GROUP):
            k = min(ROW_GROUP, n - i)
            col = pa.array(1e-3 * rng.standard_normal(k))
            writer.write_table(pa.table({"gyr_x": col}, schema=schema), row_group_size=ROW_GROUP)


def _run_measured(argv: list[str], env: dict[str, str]) -> subprocess.CompletedProcess[str]:
    """Run argv as scripts/peak_rss.py does (peak RSS from wait4's ru_maxrss); its stdout
    gets the peak_rss.py JSON line appended, so both paths parse alike."""
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        t0 = time.perf_counter()
        child = subprocess.Popen(argv, stdout=out, stderr=err, text=True, env=env)
        _, status, usage = os.wait4(child.pid, 0)
        child.returncode = os.waitstatus_to_exitcode(status)
        wall = time.perf_counter() - t0
        out.seek(0)
        err.seek(0)
        line = json.dumps({"peak_rss_bytes": usage.ru_maxrss * 1024, "wall_s": wall})
        return subprocess.CompletedProcess(
            argv, child.returncode, out.read().rstrip("\n") + "\n" + line + "\n", err.read()
        )


def _rss_row(n: int, quick: bool) -> BenchRow:
    """Peak RSS of `imulab allan FILE.parquet --json --quiet` on an n-sample log."""
    limit_mb = 600.0 if quick else 1000.0
    name = f"imulab allan {n:,}-sample Parquet, peak RSS"
    with tempfile.TemporaryDirectory(prefix="imulab-bench-") as tmp:
        path = Path(tmp) / "log.parquet"
        write_log(path, n, 100.0)
        run = [sys.executable, "-m", "imulab", "allan", str(path), "--json", "--quiet"]
        env = dict(os.environ, PYTHONPATH=str(Path(imulab.__file__).resolve().parents[1]))
        if PEAK_RSS.exists():  # a checkout: the repository's script
            cmd = [sys.executable, str(PEAK_RSS), "--json", "--", *run]
            proc = subprocess.run(cmd, capture_output=True, text=True, env=env)
        else:  # an installed wheel: the script's method (wait4's ru_maxrss) inline
            proc = _run_measured(run, env)
        lines = proc.stdout.strip().splitlines()
        measured = json.loads(lines[-1]) if lines else {}
        doc = json.loads(lines[0]) if len(lines) > 1 else None
        equal = "-"
        if quick and doc is not None:  # the log fits: compare with the in-memory computation
            y = pq.read_table(path).column("gyr_x").to_numpy()
            ref = allan_deviation(y, 100.0)
            equal = str(np.array_equal(np.array(doc["sensors"]["gyr"]["adev"][0]), ref.adev))
    ok_run = proc.returncode == 0 and doc is not None
    mb = measured.get("peak_rss_bytes", math.nan) / 1e6
    ring_mb = stream_ring_bytes(n, tau_grid(n, 100.0, "octave")[-1]) / 1e6
    note = (
        f"octave taus; {measured.get('wall_s', math.nan):.1f} s; ring {ring_mb:.0f} MB; "
        f"file {8 * n / 1e6:.0f} MB of float64"
        + (f"; equal to in-memory bit for bit: {equal}" if quick else "")
        + ("" if ok_run else f"; FAILED: {proc.stderr.strip()[-200:]}")
    )
    ok = ok_run and mb <= limit_mb and (not quick or equal == "True")
    return BenchRow(name, mb, "", math.nan, math.nan, f"<= {limit_mb:g} MB", ok, note, unit="MB")


#: glibc's mallopt parameters (malloc.h).
_M_TRIM_THRESHOLD, _M_MMAP_MAX = -1, -4
_DEFAULT_TRIM_THRESHOLD, _DEFAULT_MMAP_MAX = 128 * 1024, 65536


def _freed_block_stays() -> bool:
    """True when freeing a 16 MB array leaves it resident (what freed_memory_kept asks of
    glibc); False where it went back to the kernel or /proc cannot tell."""
    block = np.ones(2 << 20)  # 16 MB, touched
    held = status_kib("VmRSS")
    del block
    return held > 0 and held - status_kib("VmRSS") < 1_000


@contextlib.contextmanager
def freed_memory_kept() -> Iterator[bool]:
    """Within the block, glibc's malloc keeps freed memory (every block from the heap, whose top
    is never returned), so the anchor's per-tau temporaries reuse pages already faulted in;
    glibc's default thresholds come back after it. Yields whether it took (a freed 16 MB array
    checked to stay resident): False where mallopt is missing (not glibc) or had no effect.

    allantools allocates a few n-sized arrays per tau and frees them; by default glibc maps each
    large one afresh and unmaps it when freed, so every call pays the kernel's page faults and
    zeroing again. On this VM a 4 KiB fault costs from ~0.2 us to several us as the host's state
    changes: allantools' dense call on 190,001 samples measured 33 ms, then 230 to 330 ms minutes
    later, its octave call 7 to 9 ms against 53 to 58 ms, and on 1e7 samples 1.1 to 1.3 s
    against 1.6 to 1.9 s (ours, which reuses its scratch, did not move). With this the anchor runs
    at its best whatever the host does, so the ratios are the algorithms', not the page faults'.
    """
    try:
        mallopt = ctypes.CDLL(None).mallopt
    except (AttributeError, OSError):
        yield False
        return
    mallopt.argtypes = (ctypes.c_int, ctypes.c_int)
    kept = bool(mallopt(_M_TRIM_THRESHOLD, 1 << 30) and mallopt(_M_MMAP_MAX, 0))
    try:
        yield kept and _freed_block_stays()
    finally:
        mallopt(_M_MMAP_MAX, _DEFAULT_MMAP_MAX)
        mallopt(_M_TRIM_THRESHOLD, _DEFAULT_TRIM_THRESHOLD)


#: allantools timed in a fresh interpreter with glibc's own malloc settings (what a user's
#: script gets): best of 5 calls after one warm-up, seconds, as JSON.
_DEFAULTS_PROBE = """
import json, sys, time
import numpy as np
import allantools
from imulab.core.allan import tau_grid
n, taus = int(sys.argv[1]), sys.argv[2]
y = np.random.default_rng(0).standard_normal(n)
mf = tau_grid(n, 1.0, taus).astype(np.float64)
allantools.oadev(y, rate=1.0, data_type="freq", taus=mf)
best = float("inf")
for _ in range(5):
    t = time.perf_counter()
    allantools.oadev(y, rate=1.0, data_type="freq", taus=mf)
    best = min(best, time.perf_counter() - t)
print(json.dumps({"s": best}))
"""


def _fault_rows(kept_rows: list[BenchRow]) -> list[BenchRow]:
    """allantools on 190,001 samples with glibc's defaults (a fresh process) beside the same
    call with its freed memory kept (the speed rows' anchor, this run): how much of the anchor's
    time page faults would be. Informational (no goal)."""
    rows = []
    env = dict(os.environ, PYTHONPATH=str(Path(imulab.__file__).resolve().parents[1]))
    for taus in ("octave", "dense"):
        label = f"190,001 samples, {taus} taus"
        public = (r for r in kept_rows if r.name.startswith("allan_deviation"))
        kept = next(r for r in public if label in r.name)
        proc = subprocess.run(
            [sys.executable, "-c", _DEFAULTS_PROBE, "190001", taus],
            capture_output=True, text=True, env=env, timeout=600,
        )  # fmt: skip
        lines = proc.stdout.strip().splitlines()
        t_default = json.loads(lines[-1])["s"] if proc.returncode == 0 and lines else math.nan
        rows.append(
            BenchRow(
                name=f"allantools oadev, {label}: memory kept vs glibc defaults",
                ours_s=kept.anchor_s,
                anchor="the same call, glibc's defaults (fresh process)",
                anchor_s=t_default,
                ratio=t_default / kept.anchor_s,
                target="-",
                ok=True,
                note="the page faults the speed rows' anchor is spared; informational",
            )
        )
    return rows


def run(quick: bool) -> list[BenchRow]:
    """Public call and kernel vs allantools on 190,001 and 10,000,000 samples (quick:
    1,000,000), octave and dense, and (not quick) on 100,001 samples with every tau; the kernel
    vs the memory floor (1e7 samples); (not quick) the anchor with glibc's defaults; the
    Parquet peak RSS (a child process). The timed rows run with freed memory kept
    (:func:`freed_memory_kept`), so page faults time neither side."""
    big = 1_000_000 if quick else 10_000_000
    rows: list[BenchRow] = []
    big_repeats = 3 if quick else 5
    with freed_memory_kept() as kept:
        for taus in ("octave", "dense"):
            rows += _speed_rows(190_001, taus, 11, anchor_repeats=5, quick=quick, kept=kept)
            rows += _speed_rows(big, taus, big_repeats, anchor_repeats=1, quick=quick, kept=kept)
        if not quick:  # every tau, as Stable32's all-tau plots (allantools takes ~5 s here)
            rows += _speed_rows(100_001, "all", 3, anchor_repeats=1, quick=quick, kept=kept)
        rows.append(_floor_row(10_000_000, repeats=7, quick=quick))
    if not quick:
        rows += _fault_rows(rows)
    rows.append(_rss_row(2_000_000 if quick else 100_000_000, quick))
    return rows
