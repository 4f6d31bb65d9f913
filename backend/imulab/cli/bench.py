"""``imulab bench``: speed and accuracy against the anchors installed with ``imulab[bench]``.

Each area (backend/imulab/bench/<area>.py) times ours and its anchor in the same run and prints
the ratio, so the figures hold on a shared, noisy machine. The README's tables come from here.
With ``--check`` the command exits 1 when a goal is not met: the headline targets in a full run,
the sanity bounds of :func:`imulab.bench.quick_sane` with ``--quick`` (what CI runs).
"""

from __future__ import annotations

import argparse
import importlib
import json
import math
import sys
from typing import Any

from imulab.bench import BenchRow, failed_goals

AREAS = ("allan", "kalman", "attitude", "sim", "serve", "bags", "batch", "parse")


def register(sub: Any) -> None:
    """Add the ``bench`` sub-command."""
    p = sub.add_parser("bench", help="speed and accuracy against the anchors ([bench] extra)")
    p.add_argument("--quick", action="store_true", help="smaller inputs (about a minute in all)")
    p.add_argument(
        "--only", default=",".join(AREAS), help=f"comma-separated areas among {', '.join(AREAS)}"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--check",
        action="store_true",
        help="exit 1 when a goal is not met (with --quick: the sanity bounds, not the targets)",
    )
    p.set_defaults(func=run)


def _fmt(value: float, unit: str) -> str:
    if not math.isfinite(value):
        return "-"
    if unit == "s":
        return f"{value * 1e3:.3f} ms" if value < 1 else f"{value:.3f} s"
    return f"{value:.3g} {unit}"


def _print_table(rows: list[BenchRow]) -> None:
    header = f"{'benchmark':<52} {'ours':>12} {'anchor':>12} {'ratio':>9}  {'target':<12} ok  note"
    print(header)
    print("-" * len(header))
    for r in rows:
        ratio = f"{r.ratio:.1f}x" if math.isfinite(r.ratio) else "-"
        print(
            f"{r.name:<52} {_fmt(r.ours_s, r.unit):>12} {_fmt(r.anchor_s, r.unit):>12} "
            f"{ratio:>9}  {r.target:<12} {'yes' if r.ok else 'NO':<3} "
            f"{(r.anchor + '; ' if r.anchor else '') + r.note}"
        )


def run(args: argparse.Namespace) -> int:
    """Run the selected benchmark areas and print their rows."""
    areas = [a.strip() for a in args.only.split(",") if a.strip()]
    rows: list[BenchRow] = []
    for area in areas:
        if area not in AREAS:
            print(f"imulab bench: unknown area {area!r}; choose from {AREAS}", file=sys.stderr)
            return 2
        module = importlib.import_module(f"imulab.bench.{area}")
        rows.extend(module.run(quick=args.quick))
    if args.json:
        print(json.dumps({"quick": args.quick, "rows": [r.__dict__ for r in rows]}, default=str))
    else:
        _print_table(rows)
    failed = failed_goals(rows, args.quick) if args.check else []
    for r in failed:
        goal = "sanity bound" if args.quick else f"target {r.target}"
        print(f"imulab bench: goal not met ({goal}): {r.name}", file=sys.stderr)
    return 1 if failed else 0
