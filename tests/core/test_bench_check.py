"""``imulab bench --check``: rows failing a full run's targets or a quick run's sanity bounds."""

from __future__ import annotations

import math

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
