"""Logs that never rest: vibration everywhere (a multirotor in flight, a running engine).

The Allan deviation describes a sensor's noise only when the log is static. A log that moves
slowly shows it in the spread (:func:`imulab.core.noise_floor.motion_note`); a log that vibrates all
the time raises its own short-term noise floor too, so that check passes it. Here the quietest
window is compared with what a MEMS sensor's noise can be at the log's rate: a consumer
accelerometer's density stays below about 400 ug/sqrt(Hz) and a gyroscope's below about
0.03 deg/s/sqrt(Hz), i.e. a per-sample std below ``density * sqrt(rate / 2)``. A quietest window
several times above that never rested.
"""

from __future__ import annotations

import math

import numpy as np

from imulab.core.units import GRAVITY

#: Largest white-noise density of a MEMS sensor: acc (m/s^2/sqrt(Hz)), gyr (rad/s/sqrt(Hz)).
MAX_DENSITY = {"acc": 400e-6 * GRAVITY, "gyr": math.radians(0.03)}
#: How many times that noise the quietest window must exceed to count as vibrating.
FACTOR = 3.0
#: Window length in seconds.
WINDOW_S = 0.5


def quietest_std(values: np.ndarray, rate: float, enough: float = -math.inf) -> float:
    """Smallest per-window (max over axes) std of (n, 3) ``values`` over windows of WINDOW_S;
    windows are taken ``WINDOWS_AT_ONCE`` at a time, and the search stops at the first group
    whose smallest is at most ``enough`` (that smallest is returned: the answer to "is any
    window this quiet?" without reading a static log of millions of samples to its end)."""
    w = max(5, int(round(WINDOW_S * rate)))
    k = values.shape[0] // w
    if k < 2:
        return float("nan")
    blocks = values[: k * w].reshape(k, w, values.shape[1])
    step = max(1, WINDOWS_AT_ONCE)
    quietest = math.inf
    for i in range(0, k, step):
        quietest = min(quietest, float(np.min(blocks[i : i + step].std(axis=1).max(axis=1))))
        if quietest <= enough:
            break
    return quietest


#: Windows whose std is taken at once (bounds the temporaries on a log of millions of samples).
WINDOWS_AT_ONCE = 4096


def never_rests(group: str, values: np.ndarray, rate: float) -> str | None:
    """A warning when sensor ``group`` (acc m/s^2 or gyr rad/s) vibrates in every window."""
    if group not in MAX_DENSITY:
        return None
    floor = MAX_DENSITY[group] * math.sqrt(rate / 2.0)
    quiet = quietest_std(values, rate, enough=FACTOR * floor)
    if not math.isfinite(quiet) or quiet <= FACTOR * floor:
        return None
    unit = "m/s^2" if group == "acc" else "rad/s"
    return (
        f"this log never rests: the {group} varies by {quiet:.3g} {unit} (std) even in its "
        f"quietest {WINDOW_S:g} s window, {quiet / floor:.0f}x the most a MEMS sensor's noise "
        "can be at this rate (motion or vibration throughout): its Allan deviation shows that, "
        "not the sensor; characterize the sensor on a static recording"
    )
