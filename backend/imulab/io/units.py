"""Units decided from the data when the header names none.

* Accelerometer: the norm at rest (median of |acc| over the stillest windows) is about 9.81 in
  m/s^2, 1 in g, 1000 in mg; near 0 the log holds no gravity (linear acceleration); anything
  else is raw counts or a scale this module cannot name.
* Gyroscope: rad/s or deg/s from the tilt the gyroscope predicts. Over 1 s spans whose ends are
  free of linear acceleration, the gravity direction the accelerometer sees at the start is
  carried to the end by the integrated gyroscope (read once as rad/s, once as deg/s) and
  compared with the direction the accelerometer sees at the end; the unit whose prediction is
  several times closer wins. Without enough rotation: rates beyond 35 rad/s (no MEMS range), a
  rest level beyond 0.5 rad/s (no MEMS bias) or a noise at rest beyond 3x the most a MEMS
  gyroscope's can be (0.03 deg/s/sqrt(Hz)) mean deg/s; else the choice cannot be made.
* Magnetometer: the Earth's field is 25 to 65 uT, read as 15-100 uT, 0.15-1 gauss, 15-100 mG
  or 15,000-100,000 nT (room for local distortion).

Each function returns a :class:`Decision`: the unit (None when it cannot be decided) and why.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from imulab.core.rows import row_norms
from imulab.core.units import GRAVITY
from imulab.io.timebase import median_step_of

#: Seconds per window when looking for the stillest part of a log.
STILL_WINDOW_S = 0.5
#: Fraction of windows (the stillest) whose median norm is the norm at rest.
STILL_FRACTION = 0.1
#: Spans over which the gyroscope's tilt prediction is compared with the accelerometer (s),
#: tried in turn (short spans for fast rotation).
TILT_SPANS_S = (1.0, 0.25)
#: Share of informative spans one unit must win (``CANONICAL_VOTE`` in the imulab layout, whose
#: gyr_x columns are rad/s unless the data say otherwise clearly).
TILT_VOTE = 0.75
CANONICAL_VOTE = 0.9
#: Fewest informative spans for a tilt-based gyroscope decision.
MIN_TILT_SPANS = 5


@dataclass(frozen=True)
class Decision:
    """A unit decided from the data.

    Attributes:
        unit: canonical unit (a key of ``UNIT_SCALE[group]``), or None when it cannot be told.
        why: the evidence, in words (what was measured).
    """

    unit: str | None
    why: str


def _windows(n: int, rate: float) -> int:
    return max(5, min(n // 4 or 1, int(round(STILL_WINDOW_S * rate))))


def rest_norm(values: np.ndarray, rate: float) -> float:
    """Median |v| over the stillest windows (lowest std of |v|) of (n, 3) ``values``."""
    norm = row_norms(values)
    w = _windows(norm.size, rate)
    k = norm.size // w
    if k < 1:
        return float(np.median(norm))
    blocks = norm[: k * w].reshape(k, w)
    order = np.argsort(blocks.std(axis=1))
    quiet = blocks[order[: max(1, int(math.ceil(STILL_FRACTION * k)))]]
    return float(np.median(quiet))


def decide_acc(values: np.ndarray, rate: float) -> Decision:
    """The accelerometer's unit from its norm at rest (see the module docstring)."""
    norm = rest_norm(values, rate)
    for unit, g in (("m/s^2", GRAVITY), ("g", 1.0), ("mg", 1000.0)):
        if 0.85 * g < norm < 1.15 * g:
            return Decision(unit, f"its norm at rest is {norm:.4g}, about 1 g in {unit}")
    if norm < 0.25 * GRAVITY and norm < 0.25 * 1000.0 and norm < 0.3:
        return Decision(None, f"its norm at rest is {norm:.3g}: it holds no gravity")
    return Decision(
        None,
        f"its norm at rest is {norm:.4g}, not near 9.81 m/s^2, 1 g or 1000 mg (raw counts?)",
    )


def decide_mag(values: np.ndarray, rate: float) -> Decision:
    """The magnetometer's unit from the field norm (see the module docstring)."""
    norm = float(np.median(row_norms(values)))
    for unit, lo, hi in (
        ("uT", 15.0, 100.0),
        ("gauss", 0.15, 1.0),
        ("mgauss", 150.0, 1000.0),
        ("nT", 15e3, 1e5),
    ):
        if lo <= norm <= hi:
            return Decision(unit, f"its median norm {norm:.4g} is the Earth's field in {unit}")
    return Decision(None, f"its median norm {norm:.4g} is not the Earth's field in uT, gauss or nT")


def _rotate(v: np.ndarray, w: np.ndarray, dt: np.ndarray) -> np.ndarray:
    """Body-frame vectors (P, 3) after the body turns by rates w (P, 3) over dt (P,):
    v' = R(-w dt) v (Rodrigues)."""
    theta = np.linalg.norm(w, axis=1) * dt
    with np.errstate(invalid="ignore", divide="ignore"):
        k = np.where(theta[:, None] > 0, -w / np.linalg.norm(w, axis=1, keepdims=True), 0.0)
    c, s = np.cos(theta)[:, None], np.sin(theta)[:, None]
    kv = np.sum(k * v, axis=1, keepdims=True)
    kxv = np.column_stack(
        (
            k[:, 1] * v[:, 2] - k[:, 2] * v[:, 1],
            k[:, 2] * v[:, 0] - k[:, 0] * v[:, 2],
            k[:, 0] * v[:, 1] - k[:, 1] * v[:, 0],
        )
    )
    return v * c + kxv * s + k * kv * (1.0 - c)


def _angle(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    cos = np.sum(a * b, axis=1) / (np.linalg.norm(a, axis=1) * np.linalg.norm(b, axis=1))
    return np.degrees(np.arccos(np.clip(cos, -1.0, 1.0)))


def tilt_predictions(
    gyr: np.ndarray, acc: np.ndarray, t: np.ndarray, scales: tuple[float, ...], span_s: float
) -> tuple[list[np.ndarray], np.ndarray, np.ndarray]:
    """Gravity directions the gyroscope predicts at the end of each span, and the measured ones.

    gyr (n, 3) in the source unit (read x each of ``scales``), acc (n, 3) in m/s^2, t (n,) in
    s. Spans of ``span_s`` start every quarter span; both ends must read |acc| within 5 % of g
    (averaged over 0.05 s). Returns ([(P, 3) unit vectors per scale], (P, 3) measured at the end,
    (P, 3) unit vectors measured at the start). Spans are spread over the whole log.
    """
    rate = 1.0 / median_step_of(t)  # np.median(np.diff(t)), without the (n - 1,) copies
    span = int(round(span_s * rate))
    avg = max(1, int(round(0.05 * rate)))
    empty = np.zeros((0, 3))
    if span < 4 or acc.shape[0] < span + avg + 1:
        return [empty for _ in scales], empty, empty
    kernel = np.ones(avg) / avg
    smooth = np.empty((acc.shape[0], 3))
    for i in range(3):  # a column at a time: one (n,) temporary, not three and a stack
        smooth[:, i] = np.convolve(acc[:, i], kernel, mode="same")
    starts = np.arange(0, acc.shape[0] - span - 1, max(1, span // 4))
    starts = starts[_quiet(smooth, starts) & _quiet(smooth, starts + span)]
    if starts.size > 400:
        starts = starts[np.linspace(0, starts.size - 1, 400).astype(int)]
    if starts.size == 0:
        return [empty for _ in scales], empty, empty
    v0 = smooth[starts] / np.linalg.norm(smooth[starts], axis=1, keepdims=True)
    out = []
    for scale in scales:
        v = v0
        for k in range(span):
            i = starts + k
            v = _rotate(v, gyr[i] * scale, t[i + 1] - t[i])
        out.append(v)
    return out, smooth[starts + span], v0


def _quiet(smooth: np.ndarray, at: np.ndarray) -> np.ndarray:
    """Whether |smooth| is within 5 % of g at the rows ``at`` (m,) of smooth (n, 3) m/s^2: the
    norms of those rows alone (each row's the same as over the whole array), not an (n, 3)
    temporary for a few thousand rows."""
    return np.abs(np.linalg.norm(smooth[at], axis=1) - GRAVITY) < 0.05 * GRAVITY


def decide_gyr(
    gyr: np.ndarray, acc: np.ndarray | None, t: np.ndarray, vote: float = 0.75
) -> Decision:
    """rad/s or deg/s from the data (see the module docstring). ``acc`` in m/s^2 or None;
    ``vote``: the share of informative spans a unit must win (higher where the layout already
    says rad/s)."""
    rate = 1.0 / float(np.median(np.diff(t)))
    if acc is not None:
        for span_s in TILT_SPANS_S:
            decided = _tilt_vote(gyr, acc, t, span_s, vote)
            if decided is not None:
                return decided
    peak = float(np.max(np.abs(gyr)))
    if peak > 35.0:
        return Decision("deg/s", f"it reaches {peak:.4g}, beyond any MEMS range in rad/s")
    level, noise = _gyro_at_rest(gyr, acc, rate)
    if level is not None and level > 0.5:
        return Decision("deg/s", f"its level at rest is {level:.3g}, beyond any MEMS bias in rad/s")
    floor = MAX_GYRO_DENSITY * math.sqrt(rate / 2.0)
    if noise is not None and noise > NOISE_FACTOR * floor:
        return Decision(
            "deg/s",
            f"its noise at rest is {noise:.3g} per sample, {noise / floor:.0f}x the most a MEMS "
            "gyroscope's noise can be in rad/s at this rate",
        )
    rest = level if level is not None else float("nan")
    return Decision(
        None, f"too little rotation to test it and small rates (peak {peak:.3g}, rest {rest:.3g})"
    )


def _tilt_vote(
    gyr: np.ndarray, acc: np.ndarray, t: np.ndarray, span_s: float, vote: float = TILT_VOTE
) -> Decision | None:
    """The unit whose tilt prediction is closer on at least ``TILT_VOTE`` of the spans where
    the two readings predict directions more than 3 deg apart and the measured tilt changes by
    more than 3 deg, or None."""
    (p_rad, p_deg), end, v0 = tilt_predictions(gyr, acc, t, (1.0, math.pi / 180.0), span_s)
    if end.shape[0] == 0:
        return None
    informative = (_angle(p_rad, p_deg) > 3.0) & (_angle(v0, end) > 3.0)
    n = int(informative.sum())
    if n < MIN_TILT_SPANS:
        return None
    e_rad = _angle(p_rad[informative], end[informative])
    e_deg = _angle(p_deg[informative], end[informative])
    share = float(np.mean(e_rad < e_deg))
    for unit, won, e_win, e_lose in (
        ("rad/s", share, e_rad, e_deg),
        ("deg/s", 1 - share, e_deg, e_rad),
    ):
        if won >= vote:
            return Decision(
                unit,
                f"on {100 * won:.0f} % of {n} spans of {span_s:g} s its integrated tilt is closer "
                f"to the accelerometer's as {unit} (median error {float(np.median(e_win)):.2g} "
                f"deg, {float(np.median(e_lose)):.2g} deg the other way)",
            )
    return None


#: Largest std of |acc| (m/s^2) in the stillest windows for the log to count as resting.
REST_ACC_STD = 0.1


#: Largest white-noise density of a MEMS gyroscope, rad/s/sqrt(Hz) (0.03 deg/s/sqrt(Hz)).
MAX_GYRO_DENSITY = math.radians(0.03)
#: How many times that noise (per sample) a gyroscope at rest must show to be read as deg/s.
NOISE_FACTOR = 3.0


def _gyro_at_rest(
    gyr: np.ndarray, acc: np.ndarray | None, rate: float
) -> tuple[float | None, float | None]:
    """(median |gyr|, median per-axis std of gyr) over the windows where the accelerometer is
    stillest, when those windows are at rest (std of |acc| below ``REST_ACC_STD``); with no
    accelerometer, (the level over the gyroscope's own stillest windows, None). (None, None)
    when the log never rests."""
    if acc is None:
        return rest_norm(gyr, rate), None
    w = _windows(acc.shape[0], rate)
    k = acc.shape[0] // w
    if k < 1:
        return None, None
    a = row_norms(acc[: k * w]).reshape(k, w)
    blocks = gyr[: k * w].reshape(k, w, 3)
    std = a.std(axis=1)
    pick = np.argsort(std)[: max(1, int(math.ceil(STILL_FRACTION * k)))]
    if float(np.median(std[pick])) > REST_ACC_STD:
        return None, None
    level = float(np.median(np.linalg.norm(blocks[pick], axis=2)))
    noise = float(np.median(blocks[pick].std(axis=1)))
    return level, noise
