"""The cutoff search's verdict in words (what it found, and whether the held-out half agrees)."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence

from imulab.eval.tuning.results import (
    MIN_GAIN,
    SAME_WITHIN,
    SENSOR_NAMES,
    GridPoint,
    SettingScore,
)


def _describe(setting: Mapping[str, float | None]) -> str:
    parts = [f"{c:.3g} Hz on the {SENSOR_NAMES[s]}" for s, c in setting.items() if c is not None]
    if len(parts) == 1:
        return f"a {parts[0].replace(' on the', ' cutoff on the', 1)}"
    return "cutoffs of " + ", ".join(parts[:-1]) + " and " + parts[-1]


def _compare(new: float, old: float) -> str:
    if not (math.isfinite(new) and math.isfinite(old)):
        return "not comparable"
    if abs(new - old) <= SAME_WITHIN * old:
        return "about the same"
    return "lower" if new < old else "higher"


def _knees(grid: Sequence[GridPoint], metric: str, none_value: float) -> list[str]:
    """Per sensor, over the trials with every other sensor unfiltered: the highest cutoff that
    adds more than 10 % to the no-filter error."""
    out = []
    for sensor in dict.fromkeys(g.sensor for g in grid):
        worse = [
            g.cutoff_hz
            for g in grid
            if g.sensor == sensor
            and g.cutoff_hz is not None
            and all(c is None for s, c in g.setting.items() if s != sensor)
            and g.rmse.value(metric) > 1.1 * none_value
        ]
        if worse:
            out.append(f"{max(worse):.3g} Hz on the {SENSOR_NAMES[sensor]}")
    return out


def _verdict(
    estimator: str,
    metric: str,
    sensors: tuple[str, ...],
    cutoffs: tuple[float, ...],
    best: SettingScore,
    none: SettingScore,
    thesis: SettingScore | None,
    grid: Sequence[GridPoint],
    split_time: float,
) -> str:
    half = f"the tuning half (the first half of the scored samples, t < {split_time:.1f} s)"
    nb, nh = none.tune.value(metric), none.held_out.value(metric)
    if best.setting is None or all(c is None for c in best.setting.values()):
        words = [SENSOR_NAMES[s] for s in sensors]
        names = words[0] if len(words) == 1 else ", ".join(words[:-1]) + " or " + words[-1]
        text = (
            f"The best filter for {estimator}'s {metric} attitude error here is no filter at all: "
            f"no cutoff tried ({min(cutoffs):.3g} to {max(cutoffs):.3g} Hz) on the {names} "
            f"lowers it by {100 * MIN_GAIN:.0f} % or more from the unfiltered {nb:.3f} deg on "
            f"{half}; unfiltered it is {nh:.3f} deg on the held-out second half."
        )
        knees = _knees(grid, metric, nb)
        if knees:
            text += (
                " The highest cutoff that adds more than 10 % to it (others unfiltered) is "
                + ", ".join(knees)
                + "."
            )
    else:
        bt, bh = best.tune.value(metric), best.held_out.value(metric)
        gain = 100.0 * (nb - bt) / nb if nb > 0 else 0.0
        plural = sum(c is not None for c in best.setting.values()) > 1
        verb = "reduce" if gain >= 100.0 * SAME_WITHIN else "barely change"
        if not plural:
            verb += "s"
        desc = _describe(best.setting)
        text = (
            f"{desc[0].upper()}{desc[1:]} {verb} {estimator}'s {metric} attitude error from "
            f"{nb:.3f} to {bt:.3f} deg ({gain:.1f} %) on {half}. "
        )
        held = _compare(bh, nh)
        if held == "lower":
            text += f"On the held-out second half it is lower too: {nh:.3f} -> {bh:.3f} deg."
        elif held == "about the same":
            text += (
                f"On the held-out second half the gain does not show ({nh:.3f} -> {bh:.3f} deg, "
                "within 1 %): it is not a reliable improvement."
            )
        else:
            text += (
                f"On the held-out second half it is worse than no filter ({nh:.3f} -> {bh:.3f} "
                "deg): the gain is a fit to the tuning half, not an improvement to rely on."
            )
    if thesis is not None:
        text += (
            f" The thesis preset gives {thesis.tune.value(metric):.3f} deg on the tuning half and "
            f"{thesis.held_out.value(metric):.3f} deg held out."
        )
    return text
