"""``imulab filter FILE -o OUT.csv``: Kalman-filter the sensor triads of a log.

Loads FILE (CSV / CSV.gz), runs :func:`imulab.core.kalman.filter_log` with a preset ("thesis",
"noise-model" or "none") and optional per-sensor q / r / cutoff, and writes the filtered log in the
loader's format with the parameters in ``#`` comment lines, one per sensor::

    # imulab filter preset=thesis smooth=false acc q=[...] r=[...] p0=[...] k_ss=[...]
    #   cutoff_hz=[...] lag_samples=[...]

(on one line). ``--json`` prints {"output", "n", "rate", "preset", "smooth", "params"}.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from imulab.cli.loadopts import add_load_options, check_output, load_log
from imulab.cli.progress import Phases, add_progress_option, wanted
from imulab.core.kalman import DEFAULT_PRESET, FILTER_PRESETS, PRESETS, filter_log
from imulab.errors import InputError

SENSOR_CHOICES = ("acc", "gyr", "mag")


def register(sub: Any) -> None:
    """Add the ``filter`` sub-command."""
    p = sub.add_parser(
        "filter",
        help="Kalman-filter the acc / gyr / mag triads of a log",
        description="Filter each sensor triad with a random-walk Kalman filter (one scalar "
        "filter per axis). Presets: thesis (R and Q from the Allan deviation at tau0, the "
        "thesis's arithmetic), noise-model (R from the white-noise fit, Q from --cutoff, "
        "default min(20 Hz, fs/4)), none (only what --q/--r/--cutoff give). q is a variance "
        "per step and r a variance, in the squared sensor unit (SI).",
    )
    p.add_argument("file", metavar="FILE", help="input log (.csv or .csv.gz)")
    add_load_options(p)
    add_progress_option(p)
    p.add_argument(
        "-o",
        "--output",
        required=True,
        help="output CSV (.csv, or compressed: .csv.gz, .xz, .bz2, .zst), or a bag of the "
        "input's kind (.bag, .mcap, a ROS 2 folder) with the filtered IMU on <topic>/filtered",
    )
    p.add_argument(
        "--preset",
        default=DEFAULT_PRESET,
        help="; ".join(f"{p.name}: {p.description}" for p in FILTER_PRESETS if not p.search),
    )
    p.add_argument(
        "--cutoff", default=None, metavar="HZ", help="-3 dB frequency, sets q = lambda r"
    )
    p.add_argument(
        "--q", default=None, metavar="A,B,C", help="process noise per axis (or one value)"
    )
    p.add_argument("--r", default=None, metavar="A,B,C", help="measurement noise per axis")
    p.add_argument(
        "--sensor",
        action="append",
        default=None,
        metavar="NAME",
        help="filter only this sensor (acc, gyr or mag; repeatable; default all present)",
    )
    p.add_argument("--smooth", action="store_true", help="RTS smoother (zero lag, offline)")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def _values(text: str | None, option: str) -> list[float] | None:
    if text is None:
        return None
    parts = [s.strip() for s in text.split(",")]
    try:
        values = [float(s) for s in parts]
    except ValueError:
        raise InputError(f"--{option} must be numbers separated by commas, got {text!r}") from None
    if len(values) not in (1, 3) or not all(math.isfinite(v) for v in values):
        raise InputError(f"--{option} takes 1 or 3 finite numbers, got {text!r}")
    return values


def _fmt(values: Any) -> str:
    if values is None:
        return "none"
    return "[" + ",".join("inf" if v is None else f"{v:.9g}" for v in values) + "]"


def comment_lines(preset: str, smooth: bool, params: dict[str, dict[str, Any]]) -> list[str]:
    """The ``# imulab filter ...`` header lines (without the ``# ``)."""
    lines = []
    for sensor, p in params.items():
        head = f"imulab filter preset={preset} smooth={'true' if smooth else 'false'} {sensor}"
        if not p["enabled"]:
            lines.append(f"{head} enabled=false")
            continue
        fields = " ".join(
            f"{key}={_fmt(p[key])}" for key in ("q", "r", "p0", "k_ss", "cutoff_hz", "lag_samples")
        )
        lines.append(f"{head} {fields}")
    return lines


def run(args: argparse.Namespace) -> int:
    """Load, filter, write; returns 0."""
    if args.preset not in PRESETS:
        raise InputError(f"--preset must be one of {', '.join(PRESETS)}, got {args.preset!r}")
    cutoff = None
    if args.cutoff is not None:
        try:
            cutoff = float(args.cutoff)
        except ValueError:
            raise InputError(f"--cutoff must be a number of Hz, got {args.cutoff!r}") from None
    q = _values(args.q, "q")
    r = _values(args.r, "r")
    if q is not None and cutoff is not None:
        raise InputError("give --q or --cutoff, not both")
    for name in args.sensor or ():
        if name not in SENSOR_CHOICES:
            raise InputError(f"--sensor must be one of {', '.join(SENSOR_CHOICES)}, got {name!r}")

    from imulab.io.formats.bagexport import is_bag_export  # lazy, as in _filter

    check_output(args, text=not is_bag_export(args.file, args.output))
    with Phases("filter", 3, wanted(args)) as phases:
        phases.step("load")
        log = load_log(args, "filter")
        result = _filter(log, args, q, r, cutoff, phases)
    _report(args, log, result)
    return 0


def _filter(
    log: Any, args: argparse.Namespace, q: Any, r: Any, cutoff: float | None, phases: Phases
) -> Any:
    """Filter the chosen sensors of ``log`` and write OUTPUT; returns the filter_log result."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.io.export import write_csv

    chosen = args.sensor or list(log.sensors())
    missing = [s for s in chosen if log.sensor(s) is None]
    if missing:
        raise InputError(f"--sensor {missing[0]}: the log has no {missing[0]} columns")
    overrides: dict[str, dict[str, Any]] = {}
    for sensor in log.sensors():
        if sensor not in chosen:
            overrides[sensor] = {"enabled": False}
            continue
        o: dict[str, Any] = {}
        if q is not None:
            o["q"] = q
        if r is not None:
            o["r"] = r
        if cutoff is not None:
            o["cutoff_hz"] = cutoff
        overrides[sensor] = o
    phases.step("filter")
    result = filter_log(log, preset=args.preset, smooth=args.smooth, overrides=overrides)
    phases.step("write")
    # -- robotics (issue 12): a bag output (.bag, .mcap, a ROS 2 folder) gets <topic>/filtered
    from imulab.io.formats.bagexport import is_bag_export, write_filtered_bag

    if is_bag_export(args.file, args.output):
        write_filtered_bag(Path(args.file), Path(args.output), result.log)
    else:  # -- end robotics
        write_csv(
            args.output, result.log, comments=comment_lines(args.preset, args.smooth, result.params)
        )
    return result


def _report(args: argparse.Namespace, log: Any, result: Any) -> None:
    """Print the JSON object or the comment lines and a one-line summary."""
    if args.json:
        out = {
            "output": str(args.output),
            "n": log.n,
            "rate": log.rate,
            "preset": args.preset,
            "smooth": bool(args.smooth),
            "params": result.params,
            "warnings": list(log.warnings),
        }
        json.dump(out, sys.stdout)
        sys.stdout.write("\n")
    else:
        for line in comment_lines(args.preset, args.smooth, result.params):
            print(line)
        print(f"wrote {log.n} samples to {args.output}")
