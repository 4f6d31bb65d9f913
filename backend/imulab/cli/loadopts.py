"""The log options every command that reads a log shares (allan, filter, attitude, evaluate, info).

``--map CHANNEL=COLUMN`` (repeatable; ``--map gyr_x=`` drops the channel), ``--units
SENSOR=UNIT`` (repeatable; t s/ms/us/ns, acc m/s^2/g/mg, gyr rad/s/deg/s, mag uT/gauss/nT),
``--rate HZ`` (no time column), ``--columns NAME,...`` (a headerless file; ``_`` skips a column),
``--frame enu|ned``, ``--topic NAME`` (bags and flight logs; repeatable) and ``--mapping
FILE.json`` (the object the HTTP API takes). They build that same mapping object, so a fix found
on the command line works in the API unchanged.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from imulab.core.log import ImuLog
from imulab.errors import InputError

#: Channels ``--map`` accepts.
CHANNELS = (
    "t",
    *(f"{s}_{a}" for s in ("acc", "gyr", "mag") for a in "xyz"),
    "qw",
    "qx",
    "qy",
    "qz",
    "movement",
)
#: Sensor groups ``--units`` accepts.
UNIT_GROUPS = ("t", "acc", "gyr", "mag")


def add_load_options(p: argparse.ArgumentParser) -> None:
    """Add the shared log options to a sub-command's parser."""
    g = p.add_argument_group("log options (how to read FILE)")
    g.add_argument(
        "--map",
        action="append",
        default=[],
        metavar="CHANNEL=COLUMN",
        help="take CHANNEL (t, acc_x..mag_z, qw..qz, movement) from COLUMN; CHANNEL= drops it",
    )
    g.add_argument(
        "--units",
        action="append",
        default=[],
        metavar="SENSOR=UNIT",
        help="unit of t (s, ms, us, ns), acc (m/s^2, g, mg), gyr (rad/s, deg/s), "
        "mag (uT, gauss, nT)",
    )
    g.add_argument("--rate", type=str, default=None, metavar="HZ", help="sample rate (no time)")
    g.add_argument(
        "--columns",
        default=None,
        metavar="NAME,...",
        help="column names for a file without a header (_ skips a column)",
    )
    g.add_argument("--frame", default=None, help="earth frame of sensors and reference: enu|ned")
    g.add_argument(
        "--topic", action="append", default=[], metavar="NAME", help="topic or message to read"
    )
    g.add_argument("--mapping", default=None, metavar="FILE.json", help="the API's mapping object")


def _pair(text: str, option: str) -> tuple[str, str]:
    key, sep, value = text.partition("=")
    if not sep or not key.strip():
        example = {"--map": "acc_x=AccX", "--units": "acc=g"}.get(option, "KEY=VALUE")
        raise InputError(f"{option} {text!r}: write it as KEY=VALUE (e.g. {option} {example})")
    return key.strip(), value.strip()


def mapping_from_args(args: argparse.Namespace) -> dict[str, Any] | None:
    """The HTTP API's mapping object built from the options (None when none was given)."""
    mapping: dict[str, Any] = {}
    if getattr(args, "mapping", None):
        try:
            loaded = json.loads(Path(args.mapping).read_text())
        except OSError as exc:
            raise InputError(f"--mapping {args.mapping}: cannot be read ({exc.strerror})") from None
        except json.JSONDecodeError as exc:
            raise InputError(
                f"--mapping {args.mapping}: not JSON ({exc.msg}, line {exc.lineno})"
            ) from None
        if not isinstance(loaded, dict):
            raise InputError(f"--mapping {args.mapping}: must hold a JSON object")
        mapping.update(loaded)
    for item in getattr(args, "map", None) or ():
        channel, column = _pair(item, "--map")
        if channel not in CHANNELS:
            raise InputError(
                f"--map {item!r}: unknown channel {channel!r}; use one of " + ", ".join(CHANNELS)
            )
        mapping[channel] = column or None
    units = dict(mapping.get("units") or {})
    for item in getattr(args, "units", None) or ():
        group, unit = _pair(item, "--units")
        if group not in UNIT_GROUPS:
            raise InputError(f"--units {item!r}: unknown sensor {group!r}; use t, acc, gyr or mag")
        units[group] = unit
    if units:
        mapping["units"] = units
    if getattr(args, "rate", None) is not None:
        mapping["rate"] = _rate(args.rate)
    if getattr(args, "columns", None):
        mapping["columns"] = [c.strip() for c in args.columns.split(",")]
    if getattr(args, "frame", None) is not None:
        frame = args.frame.strip().lower()
        if frame not in ("enu", "ned"):
            raise InputError(f"--frame must be enu or ned, not {args.frame!r}")
        mapping["frame"] = frame
    return mapping or None


def _rate(text: str) -> float:
    try:
        rate = float(text)
    except ValueError:
        raise InputError(f"--rate must be a number of Hz, not {text!r}") from None
    if not math.isfinite(rate) or rate <= 0:
        raise InputError(f"--rate must be a positive number of Hz, not {text!r}")
    return rate


def check_output(args: argparse.Namespace, text: bool = True) -> None:
    """InputError, before any work, when ``args.output`` names the input log ``args.file``
    (writing it would replace the raw data) or, for a text output (``text``), a name of a
    format that is not text (``.parquet``, ``.ulg``, ...: a CSV under it would not be read back).
    """
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.io.compression import refuse_not_text_name

    if not getattr(args, "output", None):
        return
    out, source = Path(args.output), Path(args.file)
    try:
        same = out.resolve() == source.resolve() or (out.exists() and out.samefile(source))
    except OSError:
        same = False
    if same:
        raise InputError(
            f"-o {args.output}: that is the input log; writing it would replace the raw data "
            "(choose another name)"
        )
    if text:
        refuse_not_text_name(out.name)


def load_log(args: argparse.Namespace, command: str) -> ImuLog:
    """Load ``args.file`` with the options; each loader warning goes to stderr on one line."""
    # lazy: the CLI imports every command to build its parser; this loads only when it runs
    from imulab.io.loader import load

    log = load(args.file, mapping_from_args(args), topics=tuple(getattr(args, "topic", ()) or ()))
    for w in log.warnings:
        print(f"imulab {command}: warning: {w}", file=sys.stderr)
    return log
