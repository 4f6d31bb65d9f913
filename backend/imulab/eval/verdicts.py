"""The verdicts in words on attitude errors, with every threshold they use in one place.

- :func:`filtering_verdict`: what filtering did to one estimate (the dashboard's run summary).
- :func:`input_verdicts`: each estimator's filtered / smoothed input against its raw input
  (``imulab evaluate``).
- The cutoff search (:mod:`imulab.eval.tuning`) and the statistics (:mod:`imulab.eval.stats`)
  take their thresholds from here: :data:`SEARCH_SAME_WITHIN`, :data:`SEARCH_MIN_GAIN`,
  :data:`ALPHA`.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

#: Two RMSEs are "about the same" when they differ by at most this fraction of the first plus
#: :data:`SAME_ABS_DEG` (a change below both is within what a different stretch of log gives).
SAME_REL = 0.02
SAME_ABS_DEG = 0.01
#: The cutoff search: a held-out score within this fraction of no filter is "about the same".
SEARCH_SAME_WITHIN = 0.01
#: Smallest relative gain on the tuning half for which the search changes a sensor's setting:
#: smaller gains are within what a different stretch of the log changes (measured on BROAD).
SEARCH_MIN_GAIN = 0.01
#: Significance level of the statistical tests.
ALPHA = 0.05


def compare_errors(before: float, after: float) -> str:
    """ "lower", "higher" or "same" for an RMSE going from ``before`` to ``after`` (deg)."""
    if after > before * (1.0 + SAME_REL) + SAME_ABS_DEG:
        return "higher"
    if after < before * (1.0 - SAME_REL) - SAME_ABS_DEG:
        return "lower"
    return "same"


def filtering_verdict(
    raw: Mapping[str, float | None] | None,
    filtered: Mapping[str, float | None] | None,
    nine_axis: bool,
) -> str:
    """The honest sentence on what filtering did to attitude, from the two error summaries.

    ``raw`` and ``filtered`` hold the RMSE fields (deg) of the estimate from raw and from
    filtered signals; the total error is compared for 9-axis estimates, the inclination error
    for 6-axis ones (their heading is arbitrary).
    """
    if raw is None or filtered is None:
        return "no reference orientation in this log, so the attitude error cannot be measured"
    key, what = (
        ("total_rmse_deg", "total") if nine_axis else ("inclination_rmse_deg", "inclination")
    )
    a, b = raw.get(key), filtered.get(key)
    if a is None or b is None:
        return "the attitude error could not be computed (no valid reference samples)"
    numbers = f"({a:.2f} deg -> {b:.2f} deg {what} RMSE)"
    change = compare_errors(a, b)
    if change == "higher":
        return f"filtering makes attitude worse here {numbers}"
    if change == "lower":
        return f"filtering improves attitude here {numbers}"
    return f"filtering makes no real difference to attitude here {numbers}"


def input_verdicts(rows: Sequence[Mapping[str, Any]]) -> list[str]:
    """Sentences comparing each estimator's filtered / smoothed input to its raw input.

    ``rows`` are ``imulab evaluate`` rows ("estimator", "input", "total_rmse_deg"); the last
    sentence names the lowest total error.
    """
    out = []
    by = {(r["estimator"], r["input"]): r for r in rows}
    for (est, inp), row in by.items():
        if inp == "raw" or (est, "raw") not in by:
            continue
        raw = by[(est, "raw")]["total_rmse_deg"]
        new = row["total_rmse_deg"]
        if not (math.isfinite(raw) and math.isfinite(new)):
            continue
        change = compare_errors(raw, new)
        if change == "same":
            out.append(
                f"{inp} input leaves {est}'s total error about unchanged: "
                f"{raw:.2f} deg -> {new:.2f} deg"
            )
        else:
            word = "worse" if change == "higher" else "better"
            out.append(
                f"{inp} input makes {est}'s total error {word}: {raw:.2f} deg -> {new:.2f} deg"
            )
    finite = [r for r in rows if math.isfinite(r["total_rmse_deg"])]
    if finite:
        best = min(finite, key=lambda r: r["total_rmse_deg"])
        out.append(
            f"lowest total error: {best['estimator']} on {best['input']} input, "
            f"{best['total_rmse_deg']:.2f} deg"
        )
    return out
