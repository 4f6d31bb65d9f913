"""``imulab bench --check``: rows failing a full run's targets or a quick run's sanity bounds."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from imulab.bench import BenchRow, failed_goals, quick_sane
from imulab.cli import main


def row(**kw: object) -> BenchRow:
    base: dict[str, object] = dict(
        name="r", ours_s=1e-3, anchor="", anchor_s=math.nan, ratio=math.nan, target="-", ok=True
    )
    return BenchRow(**{**base, **kw})  # type: ignore[arg-type]


def test_full_run_fails_every_no_row() -> None:
    rows = [row(name="a"), row(name="b", ok=False), row(name="c", ok=False, quick_ok=True)]
    assert [r.name for r in failed_goals(rows, quick=False)] == ["b", "c"]


def test_quick_run_judges_sanity_bounds_not_headline_targets() -> None:
    timed = dict(anchor="x", anchor_s=5e-3, target=">= 10x")
    assert quick_sane(row(ratio=5.0, ok=False, **timed))  # 5x: short of 10x, faster than x
    assert not quick_sane(row(ratio=0.8, ok=False, **timed))  # slower than the anchor
    assert not quick_sane(row(ratio=math.nan, **timed))
    assert not quick_sane(row(ours_s=math.nan))  # measured nothing
    assert not quick_sane(row(anchor="vqf", anchor_s=math.nan))  # the anchor did not run
    assert quick_sane(row(target="faster", ok=False, anchor="x", anchor_s=1e-3, ratio=0.3))
    assert not quick_sane(row(quick_ok=False))  # an area's own bound wins
    assert quick_sane(row(ok=False, quick_ok=True))


def test_check_exit_code_of_a_real_quick_run(capsys) -> None:
    assert main(["bench", "--quick", "--only", "sim", "--check"]) == 0
    assert "simulate static" in capsys.readouterr().out


def test_quick_parse_bench_checks_the_values(capsys) -> None:
    """The parse area's row is judged by its values too: the compiled parse's equal pyarrow's."""
    assert main(["bench", "--quick", "--only", "parse", "--check"]) == 0
    assert "bit for bit pyarrow's" in capsys.readouterr().out


#: Run in a fresh interpreter, as `imulab bench` is: how much of a freed 64 MB array goes back
#: to the kernel inside freed_memory_kept and after it (KiB of RSS). A long-lived process's heap
#: (the test suite's) holds other blocks whose layout the measurement would depend on.
_KEPT_PROBE = """
import json
import numpy as np
from imulab.bench import status_kib
from imulab.bench.allan import freed_memory_kept

def dropped_on_free():
    block = np.ones(8 << 20)  # 64 MB, touched
    held = status_kib("VmRSS")
    del block
    return held - status_kib("VmRSS")

with freed_memory_kept() as kept:
    inside = dropped_on_free()
outside = dropped_on_free()
with freed_memory_kept() as kept_again:
    again = dropped_on_free()
print(json.dumps({"kept": kept, "kept_again": kept_again, "inside": inside, "outside": outside,
                  "again": again}))
"""


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="glibc's mallopt, /proc")
def test_freed_memory_is_kept_inside_the_allan_bench_block_only() -> None:
    """Inside freed_memory_kept a freed 64 MB array stays resident (its pages are reused by the
    next allocation, not faulted in again); after it, glibc returns such an array to the kernel;
    the block reports that it took, a second time too."""
    out = subprocess.run(
        [sys.executable, "-c", _KEPT_PROBE], capture_output=True, text=True, check=True, timeout=60
    )
    got = json.loads(out.stdout)
    if not got["kept"]:
        pytest.skip("not glibc")
    assert got["inside"] < 8_000  # KiB: the array stays mapped
    assert got["outside"] > 60_000  # glibc's defaults again: returned
    assert got["kept_again"] and got["again"] < 8_000  # a second block works as the first
