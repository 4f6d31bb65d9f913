"""The progress bar every long CLI command draws on stderr (tqdm), and its ``--quiet`` option.

A bar is drawn only after :data:`DELAY_S` of work, and only when stderr is a terminal and
neither ``--quiet`` nor ``--json`` was given, so pipes, logs and machine-read output never see
it. A command advances it through the phases it really has (load, one step per sensor or
estimator, write): :class:`Phases`; a long loop with its own count (Allan's chunked passes, a
batch's logs) passes :meth:`Phases.counter` as its callback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from typing import Any

from tqdm import tqdm

#: A bar appears only once its command has run this long [s]; short runs stay silent.
DELAY_S = 1.0


def add_progress_option(p: argparse.ArgumentParser) -> None:
    """Add ``--quiet`` (no progress bar on stderr) to a sub-command's parser."""
    p.add_argument("--quiet", action="store_true", help="no progress bar on stderr")


def wanted(args: argparse.Namespace) -> bool:
    """True when a bar should be drawn: stderr is a tty, no ``--quiet``, no ``--json``."""
    quiet = bool(getattr(args, "quiet", False)) or bool(getattr(args, "json", False))
    return not quiet and sys.stderr.isatty()


class Phases:
    """A bar over ``total`` steps named as they start; draws nothing when ``enabled`` is false.

    ``step(name)`` marks the previous phase done and shows ``name`` as the one running;
    ``close()`` completes the bar and removes it from the terminal.
    """

    def __init__(self, label: str, total: int, enabled: bool, unit: str = "step") -> None:
        self.bar: Any = None
        if enabled:
            self.bar = tqdm(
                total=total,
                desc=label,
                unit=unit,
                file=sys.stderr,
                leave=False,
                mininterval=0.2,
                delay=DELAY_S,
            )
        self.started = False

    def step(self, name: str) -> None:
        """Finish the running phase (if any) and start the one called ``name``."""
        if self.bar is None:
            return
        if self.started:
            self.bar.update(1)
        self.started = True
        self.bar.set_postfix_str(name)

    def counter(self, name: str) -> Callable[[int, int], None] | None:
        """A ``(done, total)`` callback drawing a loop's own count, or None when disabled."""
        if self.bar is None:
            return None
        self.step(name)
        bar = self.bar

        def update(done: int, total: int) -> None:
            if bar.total != total:
                bar.reset(total=total)
            bar.update(done - bar.n)

        return update

    def close(self) -> None:
        """Complete and remove the bar."""
        if self.bar is not None:
            self.bar.close()
            self.bar = None

    def __enter__(self) -> Phases:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
