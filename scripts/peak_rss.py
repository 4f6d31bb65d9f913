#!/usr/bin/env python3
"""Peak resident memory (RSS) of a command, or of a running process over a time window.

Two modes, both read the kernel's own accounting (no sampling gaps):

- ``peak_rss.py [--json] -- CMD ARGS...`` runs CMD and reports its peak RSS: ``ru_maxrss`` of
  the child from ``wait4`` (the kernel's high-water mark of the process, kB), the wall time and
  the exit code. A command that forks keeps its largest child's peak (``ru_maxrss`` is the
  maximum over the waited-for descendants, not their sum).
- ``peak_rss.py [--json] --pid PID (--seconds S | --until-exit)`` watches a running process (a
  server during a request): it resets the process's high-water mark by writing 5 to
  ``/proc/PID/clear_refs`` (Linux >= 4.0, same user), then reads ``VmHWM`` from
  ``/proc/PID/status`` at the end, so the result is the peak over the window only. Where the
  reset is not allowed it falls back to polling ``VmRSS`` every 20 ms (``"method": "poll"``).

Output: one line ``peak RSS 812.3 MB (851762 kB) over 9.84 s`` or, with --json, an object with
``peak_rss_bytes``, ``wall_s``, ``returncode`` (command mode) and ``method``. Exit code: the
command's own (command mode), 0 otherwise, 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

POLL_S = 0.02


def status_kb(pid: int, field: str) -> int | None:
    """A ``VmXXX:`` field of /proc/PID/status in kB, or None when the process is gone."""
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except (FileNotFoundError, ProcessLookupError, PermissionError):
        return None
    for line in text.splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1])
    return None


def reset_peak(pid: int) -> bool:
    """Reset the process's VmHWM to its current RSS; False when the kernel refuses."""
    try:
        Path(f"/proc/{pid}/clear_refs").write_text("5")
    except OSError:
        return False
    return True


def measure_command(argv: list[str]) -> dict[str, object]:
    """Run argv; its peak RSS in bytes (wait4's ru_maxrss), wall time in s and exit code."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(argv)
    _, status, usage = os.wait4(proc.pid, 0)
    wall = time.perf_counter() - t0
    proc.returncode = os.waitstatus_to_exitcode(status)
    return {
        "peak_rss_bytes": int(usage.ru_maxrss) * 1024,
        "wall_s": wall,
        "returncode": proc.returncode,
        "method": "wait4",
    }


def measure_pid(pid: int, seconds: float | None) -> dict[str, object]:
    """Peak RSS in bytes of a running process over `seconds` (None: until it exits)."""
    if status_kb(pid, "VmRSS") is None:
        raise SystemExit(f"peak_rss: no process {pid}")
    t0 = time.perf_counter()
    exact = reset_peak(pid)
    peak_kb = status_kb(pid, "VmRSS") or 0
    while seconds is None or time.perf_counter() - t0 < seconds:
        now = status_kb(pid, "VmHWM" if exact else "VmRSS")
        if now is None:  # exited: the last reading stands
            break
        peak_kb = max(peak_kb, now)
        time.sleep(POLL_S)
    return {
        "peak_rss_bytes": peak_kb * 1024,
        "wall_s": time.perf_counter() - t0,
        "method": "VmHWM" if exact else "poll",
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--json", action="store_true", help="print one JSON object")
    parser.add_argument("--pid", type=int, help="watch this running process instead")
    parser.add_argument("--seconds", type=float, help="with --pid: length of the window")
    parser.add_argument("--until-exit", action="store_true", help="with --pid: until it exits")
    parser.add_argument("cmd", nargs=argparse.REMAINDER, help="-- CMD ARGS... to run")
    args = parser.parse_args(argv)
    cmd = args.cmd[1:] if args.cmd[:1] == ["--"] else args.cmd
    if args.pid is not None:
        if cmd or (args.seconds is None) == (not args.until_exit):
            parser.error("--pid takes exactly one of --seconds S or --until-exit, and no command")
        result = measure_pid(args.pid, args.seconds)
    elif cmd:
        result = measure_command(cmd)
    else:
        parser.error("give a command after -- or --pid PID")
    if args.json:
        print(json.dumps(result))
    else:
        b = int(result["peak_rss_bytes"])  # type: ignore[call-overload]
        print(
            f"peak RSS {b / 1e6:.1f} MB ({b // 1024} kB) over {result['wall_s']:.2f} s",
            file=sys.stderr,
        )
    rc = result.get("returncode", 0)
    return int(rc)  # type: ignore[call-overload]


if __name__ == "__main__":
    sys.exit(main())
