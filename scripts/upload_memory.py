#!/usr/bin/env python3
"""Peak resident memory (RSS) of one upload, stage by stage: load, then store.

Runs in one process what ``POST /api/v1/datasets`` does with a file: ``imulab.io.loader.load``
(decompress, parse, convert) and ``Store.add_dataset`` (Parquet + catalog). Before each stage
the process's high-water mark is reset (``5 > /proc/self/clear_refs``, Linux) and read back
(``VmHWM`` of ``/proc/self/status``) after it, so each line is the peak of that stage alone,
measured by the kernel, not sampled.

Usage::

    python scripts/upload_memory.py FILE.csv.gz [--json]
    python scripts/upload_memory.py --quick      # simulates a 200,000-row CSV.gz first (CI)

Output: one line per stage ``load: peak RSS 812.3 MB, 3.21 s`` (with --json an object with
``stages`` [{name, rss_before_bytes, peak_rss_bytes, wall_s}], ``rows`` and ``file_bytes``).
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from imulab.io.export import write_csv
from imulab.io.loader import load
from imulab.service.store import Store
from imulab.sim import simulate

QUICK_ROWS = 200_000


def rss_kb(field: str) -> int:
    """A ``VmXXX:`` field of /proc/self/status in kB."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {field} in /proc/self/status")


def stage(name: str, fn: Callable[[], Any]) -> tuple[Any, dict[str, Any]]:
    """Run ``fn`` with the high-water mark reset first; its result and the stage's peak RSS."""
    gc.collect()
    before = rss_kb("VmRSS") * 1024
    Path("/proc/self/clear_refs").write_text("5")
    t0 = time.perf_counter()
    value = fn()
    wall = time.perf_counter() - t0
    peak = rss_kb("VmHWM") * 1024
    return value, {"name": name, "rss_before_bytes": before, "peak_rss_bytes": peak, "wall_s": wall}


def quick_file(folder: Path, rows: int) -> Path:
    """A static mpu6050 log of ``rows`` samples at 100 Hz written as CSV.gz into ``folder``."""
    log = simulate(duration=rows / 100.0, rate=100.0, profile="static", sensor="mpu6050").log
    path = folder / "quick.csv.gz"
    write_csv(path, log)
    return path


def measure(path: Path) -> dict[str, Any]:
    """Load then store ``path`` in a fresh data directory; the stages' peaks and times."""
    with tempfile.TemporaryDirectory() as data_dir:
        store = Store(Path(data_dir))
        log, first = stage("load", lambda: load(path))
        _, second = stage("store", lambda: store.add_dataset(log, path.name))
        rows = log.n
        store.close()
    return {"file_bytes": path.stat().st_size, "rows": rows, "stages": [first, second]}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("file", nargs="?", type=Path, help="the log to upload (CSV, CSV.gz, ...)")
    parser.add_argument("--quick", action="store_true", help=f"simulate {QUICK_ROWS} rows first")
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    if args.file is None and not args.quick:
        parser.error("give a FILE or --quick")
    with tempfile.TemporaryDirectory() as folder:
        path = quick_file(Path(folder), QUICK_ROWS) if args.quick else args.file
        result = measure(path)
    if args.json:
        print(json.dumps(result))
        return 0
    print(f"{result['rows']} rows, {result['file_bytes'] / 1e6:.1f} MB file")
    for s in result["stages"]:
        print(
            f"{s['name']}: peak RSS {s['peak_rss_bytes'] / 1e6:.1f} MB "
            f"(from {s['rss_before_bytes'] / 1e6:.1f} MB), {s['wall_s']:.2f} s"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
