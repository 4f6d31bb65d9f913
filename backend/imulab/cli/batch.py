"""``imulab batch PATH_OR_GLOB... -o RESULTS.parquet``: characterize a fleet of logs on Dask.

One row per log x sensor x axis (see :mod:`imulab.service.batch`): the IEEE noise terms with their
1-sigma uncertainties in SI, the motion check, the attitude error where a reference exists, or the
error that stopped that log. ``--spec SPEC.yaml`` adds pass/fail columns against datasheet limits
(:mod:`imulab.core.spec`); ``--report`` prints a summary. A rerun skips the logs already in the
results file.
"""

from __future__ import annotations

import argparse
from typing import Any

from imulab.cli.progress import Phases, add_progress_option, wanted
from imulab.core.spec import load_spec
from imulab.errors import InputError
from imulab.service.batch import report, run_batch


def register(sub: Any) -> None:
    """Add the ``batch`` sub-command."""
    p = sub.add_parser(
        "batch",
        help="noise terms of many logs (a fleet of units) on Dask, into one Parquet table",
        description="Characterize every log named by PATH_OR_GLOB (files, directories searched "
        "recursively, or glob patterns) on a Dask cluster: one row per log, sensor and axis "
        "with the Allan noise terms and their uncertainties. Each worker reads its logs "
        "itself, so every path must be reachable from the workers.",
    )
    p.add_argument("paths", nargs="+", metavar="PATH_OR_GLOB", help="logs, folders or globs")
    p.add_argument("-o", "--output", required=True, metavar="RESULTS.parquet", help="results")
    p.add_argument(
        "--scheduler",
        metavar="tcp://HOST:PORT",
        help="an existing Dask scheduler (default: "
        "a local cluster with one worker process per core)",
    )
    p.add_argument(
        "--workers",
        type=int,
        help="local cluster size (default: the CPUs this process may use, within a "
        "container's CPU quota)",
    )
    p.add_argument("--spec", metavar="SPEC.yaml", help="datasheet limits: pass/fail columns")
    p.add_argument("--report", action="store_true", help="print a summary table at the end")
    add_progress_option(p)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the batch, write the results, print where they are (and the report when asked)."""
    if args.workers is not None and args.workers < 1:
        raise InputError(f"--workers: must be at least 1, got {args.workers}")
    limits = load_spec(args.spec) if args.spec else ()
    with Phases("batch", 1, wanted(args), unit="log") as bar:
        frame = run_batch(
            args.paths,
            out=args.output,
            scheduler=args.scheduler,
            limits=limits,
            workers=args.workers,
            progress=bar.counter("logs"),
        )
    logs = frame["path"].nunique()
    failed = frame.loc[frame["status"] != "ok", "path"].nunique()
    print(f"{logs} logs ({failed} failed), {len(frame)} rows written to {args.output}")
    if args.report:
        print(report(frame))
    return 0
