"""How many CPUs this process can use: its affinity mask, capped by a cgroup CPU quota (a
container started with ``docker run --cpus=N``), which neither ``os.cpu_count()`` nor the
affinity mask shows. Two threads spinning on one CPU's quota would run slower than one."""

from __future__ import annotations

import os
from pathlib import Path

#: Where the process's own cgroup files are (a container sees its own cgroup here).
CGROUP_ROOT = Path("/sys/fs/cgroup")


def quota_cpus(root: Path = CGROUP_ROOT) -> int | None:
    """Whole CPUs the cgroup's CPU quota allows (at least 1; 1.5 CPUs is 1), or None when there
    is no quota or it cannot be read: cgroup v2's ``cpu.max`` ("max 100000" or "150000
    100000"), else v1's ``cpu/cpu.cfs_quota_us`` over ``cpu/cpu.cfs_period_us`` (-1: none)."""
    try:
        quota, period = (root / "cpu.max").read_text().split()[:2]
        return None if quota == "max" else _whole(int(quota), int(period))
    except (OSError, ValueError):
        pass
    try:
        quota_us = int((root / "cpu" / "cpu.cfs_quota_us").read_text())
        period_us = int((root / "cpu" / "cpu.cfs_period_us").read_text())
    except (OSError, ValueError):
        return None
    return _whole(quota_us, period_us)


def _whole(quota: int, period: int) -> int | None:
    return None if quota <= 0 or period <= 0 else max(1, quota // period)


def usable_cpus() -> int:
    """CPUs this process may run on (its affinity mask, or the machine's count off Linux),
    capped by the cgroup's CPU quota."""
    try:
        cpus = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cpus = os.cpu_count() or 1
    quota = quota_cpus()
    return cpus if quota is None else min(cpus, quota)
