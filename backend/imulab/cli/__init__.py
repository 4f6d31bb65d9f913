"""The ``imulab`` command line (its contract: docs/design.md, "Contracts").

Each sub-command lives in its own module of this package and exposes ``register(subparsers)``,
which adds its parser and sets ``func`` to a callable taking the parsed arguments and returning an
exit code. Bad input raises :class:`imulab.errors.InputError`; ``main`` turns it into exit code 2
and one line on stderr.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from imulab import __version__
from imulab.errors import InputError

COMMANDS = (
    "serve",
    "simulate",
    "allan",
    "filter",
    "attitude",
    "evaluate",
    "info",
    "stats",
    "bench",
    "batch",
)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every sub-command registered."""
    parser = argparse.ArgumentParser(
        prog="imulab",
        description="Allan deviation, Kalman filtering and attitude evaluation for IMU logs.",
    )
    parser.add_argument("--version", action="version", version=f"imulab {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        module = importlib.import_module(f"imulab.cli.{name}")
        module.register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the process exit code (0 ok, 2 bad input)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except InputError as exc:
        print(f"imulab {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
