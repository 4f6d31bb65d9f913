"""The CPUs a process may use: a container's CPU quota caps the affinity mask (cgroup v2 and v1
files written here, as a container would see them)."""

from __future__ import annotations

from pathlib import Path

import pytest

from imulab import cpus


def _v2(tmp_path: Path, text: str) -> Path:
    (tmp_path / "cpu.max").write_text(text)
    return tmp_path


def _v1(tmp_path: Path, quota: str, period: str = "100000") -> Path:
    (tmp_path / "cpu").mkdir()
    (tmp_path / "cpu" / "cpu.cfs_quota_us").write_text(quota)
    (tmp_path / "cpu" / "cpu.cfs_period_us").write_text(period)
    return tmp_path


@pytest.mark.parametrize(
    ("text", "want"),
    [("max 100000\n", None), ("100000 100000\n", 1), ("150000 100000\n", 1),
     ("200000 100000\n", 2), ("50000 100000\n", 1), ("garbage\n", None)],
)  # fmt: skip
def test_cgroup_v2_quota(tmp_path: Path, text: str, want: int | None) -> None:
    assert cpus.quota_cpus(_v2(tmp_path, text)) == want


@pytest.mark.parametrize(
    ("quota", "want"), [("-1", None), ("100000", 1), ("250000", 2), ("20000", 1), ("x", None)]
)
def test_cgroup_v1_quota(tmp_path: Path, quota: str, want: int | None) -> None:
    assert cpus.quota_cpus(_v1(tmp_path, quota)) == want


def test_no_cgroup_files_no_quota(tmp_path: Path) -> None:
    assert cpus.quota_cpus(tmp_path) is None


def test_the_quota_caps_the_affinity(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(cpus.os, "sched_getaffinity", lambda pid: {0, 1, 2, 3})
    monkeypatch.setattr(cpus, "quota_cpus", lambda: None)
    assert cpus.usable_cpus() == 4
    monkeypatch.setattr(cpus, "quota_cpus", lambda: 1)
    assert cpus.usable_cpus() == 1
    monkeypatch.setattr(cpus, "quota_cpus", lambda: 8)
    assert cpus.usable_cpus() == 4  # a quota above the mask: the mask
