"""The CLI's progress bar: drawn on a real pseudo-terminal through each command's phases, absent
with --quiet, with --json and when stderr is not a terminal."""

from __future__ import annotations

import fcntl
import json
import os
import pty
import struct
import sys
import termios
import threading
from collections.abc import Iterator
from pathlib import Path

import pytest

from imulab.cli import main, progress


class Terminal:
    """A 100-column pseudo-terminal whose slave end is the process's stderr while in use; what
    the commands draw on it is read from the master end by a thread (so a full buffer never
    blocks the writer). A new pty reports 0 columns, on which tqdm draws an empty line."""

    def __init__(self) -> None:
        self.master, slave = pty.openpty()
        fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 24, 100, 0, 0))
        self.stream = os.fdopen(slave, "w", buffering=1)
        self.chunks: list[bytes] = []
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def __enter__(self) -> Terminal:
        self.saved = sys.stderr
        sys.stderr = self.stream
        return self

    def __exit__(self, *exc: object) -> None:
        sys.stderr = self.saved

    def _read(self) -> None:
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:  # the slave end was closed
                return
            if not data:
                return
            self.chunks.append(data)

    def text(self) -> str:
        """Everything drawn so far (closes the terminal)."""
        self.stream.close()
        self.reader.join(timeout=5)
        os.close(self.master)
        return b"".join(self.chunks).decode(errors="replace")


@pytest.fixture
def tty(monkeypatch: pytest.MonkeyPatch) -> Iterator[Terminal]:
    """A pseudo-terminal to put on stderr (``with tty:``, inside the test, as pytest's capture
    sets sys.stderr when the test starts), and the bar drawn from the first step (no delay)."""
    term = Terminal()
    assert term.stream.isatty()
    monkeypatch.setattr(progress, "DELAY_S", 0.0)
    yield term


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A 20 s simulated log with a reference attitude."""
    out = tmp_path_factory.mktemp("progress") / "sim.csv"
    argv = ["simulate", "--duration", "20", "--rate", "100", "--profile", "auv", "-o", str(out)]
    assert main([*argv, "--quiet"]) == 0
    return out


def test_simulate_draws_its_phases_on_a_terminal(
    tty: Terminal, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    out = tmp_path / "s.csv"
    with tty:
        assert main(["simulate", "--duration", "5", "--rate", "100", "-o", str(out)]) == 0
    drawn = tty.text()
    assert "simulate" in drawn and "1/2" in drawn and "write" in drawn
    assert "wrote" in capsys.readouterr().out  # the summary stays on stdout


def test_allan_steps_through_load_and_each_sensor(
    tty: Terminal, sim_log: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    with tty:
        assert main(["allan", str(sim_log)]) == 0
    drawn = tty.text()
    for phase in ("load", "Allan acc", "Allan gyr", "Allan mag", "3/4"):
        assert phase in drawn, phase
    assert "overlapping Allan deviation" in capsys.readouterr().out


def test_evaluate_shows_each_estimator(tty: Terminal, sim_log: Path) -> None:
    with tty:
        assert main(["evaluate", str(sim_log), "--estimators", "imulab,madgwick"]) == 0
    drawn = tty.text()
    assert "evaluate" in drawn and "madgwick" in drawn and "2/3" in drawn


@pytest.mark.parametrize("flag", [None, "--quiet", "--json"])
def test_quiet_and_json_draw_nothing_on_a_terminal(
    tty: Terminal,
    sim_log: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
    flag: str | None,
) -> None:
    argv = ["filter", str(sim_log), "-o", str(tmp_path / "f.csv")]
    with tty:
        assert main(argv + ([flag] if flag else [])) == 0
    drawn = tty.text()
    if flag is None:
        assert "filter" in drawn and "2/3" in drawn and "write" in drawn
    else:
        assert drawn == ""
    if flag == "--json":
        assert json.loads(capsys.readouterr().out)["n"] == 2000


def test_no_bar_when_stderr_is_not_a_terminal(
    monkeypatch: pytest.MonkeyPatch,
    sim_log: Path,
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    monkeypatch.setattr(progress, "DELAY_S", 0.0)
    assert main(["filter", str(sim_log), "-o", str(tmp_path / "f.csv")]) == 0
    assert main(["attitude", str(sim_log)]) == 0
    assert capsys.readouterr().err == ""
