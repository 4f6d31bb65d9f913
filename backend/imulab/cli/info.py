"""``imulab info FILE [--json]``: what the loader detected in a log, and why.

The JSON object (a contract): ``{"format", "n", "rate_hz", "duration_s", "sensors", "mapping",
"units", "frame", "reference", "warnings"}``, plus ``"topics"`` (one object per topic or stream) for
formats with several streams (bags, flight logs). ``units`` holds the source unit of each group
(converted to SI when loaded; None for a sensor the log lacks), ``frame`` the earth frame the
source used (``"ned"`` logs are converted to ENU on loading).
"""

from __future__ import annotations

import argparse
import json
from dataclasses import asdict
from pathlib import Path
from typing import Any

from imulab.cli.loadopts import add_load_options, load_log, mapping_from_args
from imulab.core.jsonable import jsonable
from imulab.core.log import ImuLog
from imulab.io import formats
from imulab.io.formats import LoadOptions


def register(sub: Any) -> None:
    """Add the ``info`` sub-command."""
    p = sub.add_parser(
        "info",
        help="what the loader detects in a log: format, columns, units, rate, frame, warnings",
        description="Read a log as every other command does and say what was detected: the "
        "format, the column of each channel, the units converted to SI, the rate, the earth "
        "frame, and every warning (with the option that overrides each decision).",
    )
    p.add_argument("file", help="IMU log (CSV, CSV.gz, zip export, or a registered format)")
    add_load_options(p)
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.set_defaults(func=run)


def describe(log: ImuLog, streams: list[dict[str, Any]] | None = None) -> dict[str, Any]:
    """The ``imulab info --json`` object of a loaded log (see the module docstring)."""
    out: dict[str, Any] = {
        "format": str(log.meta.get("format", "csv")),
        "n": int(log.n),
        "rate_hz": float(log.rate),
        "duration_s": float(log.duration),
        "sensors": list(log.sensors()),
        "mapping": dict(log.mapping),
        "units": {
            g: (log.units.get(g) if g == "t" or log.sensor(g) is not None else None)
            for g in ("t", "acc", "gyr", "mag")
        },
        "frame": str(log.meta.get("frame", "enu")),
        "reference": log.q_ref is not None,
        "warnings": list(log.warnings),
    }
    for key in ("device", "platform"):
        if key in log.meta:
            out[key] = log.meta[key]
    if log.q_ref is not None and "reference" in log.meta:
        out["reference_label"] = log.meta["reference"]
    if log.updates:
        out["held"] = {
            g: {"updates": int(idx.size), "rate_hz": _update_rate(log, idx)}
            for g, idx in log.updates.items()
        }
    if streams is not None:
        out["topics"] = streams
    return out


def _update_rate(log: ImuLog, idx: Any) -> float:
    span = float(log.t[idx[-1]] - log.t[idx[0]]) if idx.size > 1 else 0.0
    return float((idx.size - 1) / span) if span > 0 else float("nan")


def _streams(args: argparse.Namespace) -> list[dict[str, Any]] | None:
    path = Path(args.file)
    try:
        with open(path, "rb") as fh:
            head = fh.read(4096)
    except OSError:
        return None
    fmt = formats.detect(head, path.name)
    if fmt is None or fmt.streams is None:
        return None
    options = LoadOptions(mapping=mapping_from_args(args), topics=tuple(args.topic or ()))
    return [asdict(s) for s in fmt.streams(path, options)]


def run(args: argparse.Namespace) -> int:
    """Load, describe, print."""
    log = load_log(args, "info")
    info = describe(log, _streams(args))
    if args.json:
        print(json.dumps(jsonable(info), allow_nan=False))
        return 0
    print(
        f"{args.file}: {info['format']}, {log.n} samples at {log.rate:.6g} Hz "
        f"({log.duration:.6g} s)"
    )
    print(
        f"  sensors: {', '.join(info['sensors']) or 'none'}; reference: "
        f"{info.get('reference_label', 'yes') if info['reference'] else 'no'}; "
        f"earth frame of the source: {info['frame'].upper()}"
    )
    units = ", ".join(f"{g} {u}" for g, u in info["units"].items() if u is not None)
    print(f"  source units (converted to SI): {units}")
    for channel, column in info["mapping"].items():
        print(f"  {channel:<8} <- {column}")
    for g, h in info.get("held", {}).items():
        print(f"  {g} holds its value between {h['updates']} updates ({h['rate_hz']:.4g} Hz)")
    for s in info.get("topics", []):
        mark = "*" if s["chosen"] else " "
        print(
            f" {mark}stream {s['name']} ({s['kind']}, {s['msgtype']}): {s['count']} at "
            f"{s['rate_hz']:.4g} Hz"
        )
    for w in info["warnings"]:
        print(f"  warning: {w}")
    return 0
