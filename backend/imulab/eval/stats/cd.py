"""Demsar's critical-difference diagram: the data (groups within the CD) and a plotly figure."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from imulab.eval.stats.rank_tests import critical_difference
from imulab.eval.stats.results import CriticalDifference
from imulab.eval.verdicts import ALPHA


def cd_diagram(
    average_ranks: Sequence[float],
    treatments: Sequence[str],
    n_blocks: int,
    alpha: float = ALPHA,
) -> CriticalDifference:
    """Demsar's critical-difference diagram as data: sorted ranks, CD, non-different groups."""
    k = len(treatments)
    cd = critical_difference(k, n_blocks, alpha)
    order = np.argsort(np.asarray(average_ranks, dtype=np.float64), kind="stable")
    names = tuple(treatments[i] for i in order)
    ranks = tuple(float(average_ranks[i]) for i in order)
    groups: list[tuple[str, ...]] = []
    for start in range(k):
        stop = start
        while stop + 1 < k and ranks[stop + 1] - ranks[start] < cd:
            stop += 1
        if stop > start and not any(set(names[start : stop + 1]) <= set(g) for g in groups):
            groups.append(names[start : stop + 1])
    return CriticalDifference(names, ranks, cd, alpha, tuple(groups))


def cd_figure(cd: CriticalDifference, title: str = "Average rank (lower is better)") -> dict:
    """A plotly figure (plain dict, no plotly import) of the critical-difference diagram."""
    y = list(range(len(cd.treatments), 0, -1))
    traces: list[dict[str, Any]] = [
        {
            "type": "scatter",
            "mode": "markers+text",
            "x": list(cd.average_ranks),
            "y": y,
            "text": list(cd.treatments),
            "textposition": "middle right",
            "name": "average rank",
            "showlegend": False,
        }
    ]
    for g, group in enumerate(cd.groups):
        xs = [cd.average_ranks[cd.treatments.index(name)] for name in group]
        level = -0.3 * (g + 1)
        traces.append(
            {
                "type": "scatter",
                "mode": "lines",
                "x": [min(xs), max(xs)],
                "y": [level, level],
                "line": {"width": 4},
                "name": "no significant difference",
                "showlegend": g == 0,
            }
        )
    lo = min(cd.average_ranks)
    traces.append(
        {
            "type": "scatter",
            "mode": "lines",
            "x": [lo, lo + cd.critical_difference],
            "y": [len(cd.treatments) + 0.7] * 2,
            "line": {"width": 2, "color": "black"},
            "name": f"CD = {cd.critical_difference:.3f} (alpha {cd.alpha:g})",
        }
    )
    return {
        "data": traces,
        "layout": {
            "title": {"text": title},
            "xaxis": {"title": {"text": "average rank"}},
            "yaxis": {"visible": False},
        },
    }
