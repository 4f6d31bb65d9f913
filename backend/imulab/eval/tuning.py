"""Tune the pre-filter for attitude against a reference (ALGORITHMS.md sections 4 and 5).

MATLAB's ``tune`` adjusts a filter's noise offline against ground truth; this does the same for
imulab's pre-filter. When a log has a reference orientation, :func:`tune_filter_for_attitude`
searches, per sensor, the cutoff frequency of the noise-model random-walk filter (or no filter
at all) that minimizes an estimator's attitude RMSE against the reference, with BROAD's metric
(:func:`imulab.eval.metrics.attitude_errors`, movement samples where the log marks them).

Protocol
--------
- The scored samples (valid reference, and movement when marked) are split in two equal halves
  at a sample index: the search minimizes the error on the first half (the *tuning* half) and
  the chosen setting is then scored on the second (the *held-out* half), so that the verdict
  does not claim a gain that is only a fit to noise. Filter and estimator always run over the
  whole log (no restart transient at the split); only the error is split.
- Search: coordinate descent over the sensors, starting from no filter anywhere; for each sensor
  in turn every grid cutoff and "no filter" is tried with the other sensors at their current
  setting, and a change is kept only when it lowers the tuning-half error; a few passes,
  until one changes nothing. A change needs a gain of at least MIN_GAIN (1 %): smaller ones
  are noise. The start point is "no filter", so the tuned setting is never worse than no filter
  on the tuning half.
- Grid: log-spaced cutoffs (at least 5 a decade) from 0.5 Hz to 0.9 x Nyquist. With the noise-model
  preset's P0 = R and Q = lambda(cutoff) R, the filter's output depends only on the cutoff, not
  on R; R is still written into the overrides (the noise-model preset's own R,
  :func:`imulab.core.kalman.noise_model_tuning`) so that
  ``filter_log(log, preset="noise-model", overrides=result.overrides)`` reproduces the run
  as is, without refitting the noise.
- For comparison the result carries the unfiltered and the thesis-preset scores (every sensor
  filtered by ``filter_log(preset="thesis")``; ALGORITHMS.md section 4: its 2.6 Hz low-pass on a
  BROAD trial makes a good estimator several times worse).
- 6-axis estimates (no magnetometer) are measured with the constant heading offset removed, as
  ``imulab evaluate`` does, fitted separately on each half and on the whole log.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from imulab.core.attitude import ESTIMATORS, estimate_attitude
from imulab.core.jsonable import jsonable
from imulab.core.kalman import Cancelled, filter_log, noise_model_tuning, thesis_sigma
from imulab.core.log import SENSORS, ImuLog
from imulab.errors import InputError
from imulab.eval.metrics import attitude_errors, clean_quaternions
from imulab.eval.verdicts import SEARCH_MIN_GAIN, SEARCH_SAME_WITHIN

METRICS = ("total", "heading", "inclination")
#: Lowest cutoff of the default grid, Hz (below it every motion of interest is removed).
MIN_CUTOFF_HZ = 0.5
#: Highest cutoff of the default grid as a fraction of Nyquist (fs / 2).
MAX_CUTOFF_NYQUIST_FRACTION = 0.9
#: Grid density: at least this many cutoffs a decade (neighbours at most 10^(1/5) = 1.58 apart).
POINTS_PER_DECADE = 5
#: Most coordinate-descent passes over the sensors.
MAX_PASSES = 3
#: Fewest scored samples (valid reference, and movement when marked) each half needs.
MIN_SCORED_PER_HALF = 100
#: The verdict's "about the same" and the search's smallest gain (imulab.eval.verdicts).
SAME_WITHIN = SEARCH_SAME_WITHIN
MIN_GAIN = SEARCH_MIN_GAIN

SENSOR_NAMES = {"acc": "accelerometer", "gyr": "gyroscope", "mag": "magnetometer"}

ProgressCallback = Callable[[float], Any]


@dataclass(frozen=True)
class Rmse:
    """BROAD's RMSE over a set of scored samples.

    Attributes:
        total_deg, heading_deg, inclination_deg: RMSE in degrees.
        n_used: number of samples averaged over.
        heading_aligned: whether a constant heading offset was removed first (6-axis estimates).
    """

    total_deg: float
    heading_deg: float
    inclination_deg: float
    n_used: int
    heading_aligned: bool = False

    def value(self, metric: str) -> float:
        """The RMSE of ``metric`` ("total", "heading" or "inclination"), degrees."""
        return float(getattr(self, f"{metric}_deg"))


@dataclass(frozen=True)
class SettingScore:
    """One filter setting scored on the tuning half, the held-out half and the whole log.

    Attributes:
        label: "no filter", "thesis preset" or "tuned".
        setting: {sensor: cutoff in Hz or None (unfiltered)} for noise-model settings; None for
            the thesis preset (every sensor filtered with the thesis's own tuning).
        overrides: the ``filter_log(preset="noise-model", overrides=...)`` argument that
            reproduces it (None for the thesis preset: ``filter_log(preset="thesis")``).
        tune: RMSE over the tuning half (the first half of the scored samples).
        held_out: RMSE over the held-out half (the second half).
        full: RMSE over every scored sample (what ``imulab evaluate`` reports).
    """

    label: str
    setting: dict[str, float | None] | None
    overrides: dict[str, dict[str, Any]] | None
    tune: Rmse
    held_out: Rmse
    full: Rmse


@dataclass(frozen=True)
class GridPoint:
    """One trial of the search, for plotting the error against the cutoff.

    Attributes:
        pass_index: coordinate-descent pass (0-based).
        sensor: the sensor whose cutoff was varied.
        cutoff_hz: its cutoff, Hz, or None for no filter.
        setting: every tuned sensor's cutoff during the trial ({sensor: Hz or None}).
        rmse: the trial's RMSE on the tuning half.
    """

    pass_index: int
    sensor: str
    cutoff_hz: float | None
    setting: dict[str, float | None]
    rmse: Rmse


@dataclass(frozen=True)
class TuningResult:
    """The filter setting that minimizes an estimator's attitude error against a reference.

    Attributes:
        estimator: the estimator tuned for (one of ``imulab.core.attitude.ESTIMATORS``).
        metric: the minimized RMSE: "total", "heading" or "inclination".
        sensors: the sensors searched (present in the log); the others stay unfiltered.
        fs: sample rate, Hz.
        cutoffs_hz: the grid of cutoffs tried per sensor, Hz (besides "no filter").
        setting: best {sensor: cutoff in Hz or None} (every sensor of the log).
        overrides: the best setting as ``filter_log(log, preset="noise-model",
            overrides=...)`` takes it: {sensor: {"r": [3], "cutoff_hz": Hz}} or
            {sensor: {"enabled": False}} for every sensor of the log. JSON-serializable.
        best, no_filter: the tuned setting and no filter, scored (see :class:`SettingScore`).
        thesis: the thesis preset scored, or None when it could not run (``thesis_error`` says
            why).
        grid: every trial of the search, in order.
        split_index: samples [0, split_index) form the tuning half, the rest the held-out one.
        split_time_s: the log's time at the split, s.
        n_trials: distinct settings evaluated (filter + estimator runs).
        passes: coordinate-descent passes made.
        r_source: {sensor: "noise-model" (the preset's R) or "allan-tau0" (the Allan variance at
            tau0, when the preset has none)}: where the overrides' r comes from.
        verdict: plain-language summary, numbers included.
        thesis_error: the reason the thesis preset could not run, else None.
    """

    estimator: str
    metric: str
    sensors: tuple[str, ...]
    fs: float
    cutoffs_hz: tuple[float, ...]
    setting: dict[str, float | None]
    overrides: dict[str, dict[str, Any]]
    best: SettingScore
    no_filter: SettingScore
    thesis: SettingScore | None
    grid: tuple[GridPoint, ...]
    split_index: int
    split_time_s: float
    n_trials: int
    passes: int
    r_source: dict[str, str]
    verdict: str
    thesis_error: str | None = None

    @property
    def best_rmse(self) -> Rmse:
        """The tuned setting's RMSE on the tuning half (the minimized figure)."""
        return self.best.tune

    @property
    def no_filter_rmse(self) -> Rmse:
        """No filter's RMSE on the tuning half."""
        return self.no_filter.tune

    @property
    def thesis_rmse(self) -> Rmse | None:
        """The thesis preset's RMSE on the tuning half (None when it could not run)."""
        return None if self.thesis is None else self.thesis.tune

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (non-finite numbers become None)."""
        return jsonable(
            {
                "estimator": self.estimator,
                "metric": self.metric,
                "sensors": list(self.sensors),
                "fs": self.fs,
                "cutoffs_hz": list(self.cutoffs_hz),
                "setting": self.setting,
                "overrides": self.overrides,
                "best": _score_json(self.best),
                "no_filter": _score_json(self.no_filter),
                "thesis": None if self.thesis is None else _score_json(self.thesis),
                "thesis_error": self.thesis_error,
                "grid": [
                    {
                        "pass": g.pass_index,
                        "sensor": g.sensor,
                        "cutoff_hz": g.cutoff_hz,
                        "setting": g.setting,
                        **_rmse_json(g.rmse),
                    }
                    for g in self.grid
                ],
                "split_index": self.split_index,
                "split_time_s": self.split_time_s,
                "n_trials": self.n_trials,
                "passes": self.passes,
                "r_source": self.r_source,
                "verdict": self.verdict,
            }
        )


# ------------------------------------------------------------------------------ helpers


def _rmse_json(r: Rmse) -> dict[str, Any]:
    return {
        "total_rmse_deg": r.total_deg,
        "heading_rmse_deg": r.heading_deg,
        "inclination_rmse_deg": r.inclination_deg,
        "n_used": r.n_used,
    }


def _score_json(s: SettingScore) -> dict[str, Any]:
    return {
        "label": s.label,
        "setting": s.setting,
        "overrides": s.overrides,
        "tune": _rmse_json(s.tune),
        "held_out": _rmse_json(s.held_out),
        "full": _rmse_json(s.full),
    }


def default_cutoffs(fs: float) -> tuple[float, ...]:
    """The default grid: evenly log-spaced, at least 5 a decade, 0.5 Hz to 0.9 x fs / 2, in Hz.

    Values are rounded to 3 significant digits (the grid's resolution is 58 %); the top one is
    the exact 0.9 x Nyquist. A log slower than about 1.1 Hz gets that single cutoff.
    """
    top = MAX_CUTOFF_NYQUIST_FRACTION * fs / 2.0
    if top <= MIN_CUTOFF_HZ:
        return (top,)
    decades = math.log10(top / MIN_CUTOFF_HZ)
    count = max(int(math.ceil(decades * POINTS_PER_DECADE)) + 1, 2)
    grid = [float(f"{v:.3g}") for v in np.geomspace(MIN_CUTOFF_HZ, top, count)[:-1]]
    return (*sorted(set(grid)), top)


def _check_cutoffs(cutoffs_hz: Sequence[float] | None, fs: float) -> tuple[float, ...]:
    if cutoffs_hz is None:
        return default_cutoffs(fs)
    out = []
    for c in cutoffs_hz:
        v = float(c)
        if not math.isfinite(v) or v <= 0.0 or v > fs / 2.0:
            raise InputError(
                f"cutoffs_hz: every cutoff must be in (0, fs/2] = (0, {fs / 2:g}] Hz, got {c!r}"
            )
        out.append(v)
    if not out:
        raise InputError("cutoffs_hz: give at least one cutoff (no filter is always tried)")
    return tuple(sorted(set(out)))


def _reference_r(samples: np.ndarray, fs: float) -> tuple[list[float], str]:
    """r for the overrides: the noise-model preset's R, else the Allan variance at tau0.

    The filter's output does not depend on r (P0 = R, Q = lambda R): r only has to be a
    positive, meaningful variance so that the overrides are complete. The preset's R comes from
    the Allan fit, or from the second-difference noise floor on a moving log.
    """
    try:
        r = np.diag(noise_model_tuning(samples, fs).r)
        return [float(v) for v in r], "noise-model"
    except InputError:
        sigma, _, _ = thesis_sigma(samples)
        r = np.where(sigma > 0, sigma * sigma, 1.0)
        return [float(v) for v in r], "allan-tau0"


def _split_halves(log: ImuLog) -> tuple[np.ndarray, int]:
    """The cleaned reference and the index splitting the scored samples into equal halves."""
    if log.q_ref is None:
        raise InputError(
            "this log has no reference orientation (qw, qx, qy, qz): tuning the filter for "
            "attitude needs one"
        )
    q_ref = clean_quaternions(log.q_ref, "q_ref", n=log.n)
    scored = np.isfinite(q_ref).all(axis=1)
    if log.movement is not None:
        scored &= np.asarray(log.movement).astype(bool)
    idx = np.nonzero(scored)[0]
    need = 2 * MIN_SCORED_PER_HALF
    if idx.size < need:
        what = "a valid reference and movement" if log.movement is not None else "a valid reference"
        raise InputError(
            f"q_ref: only {idx.size} samples with {what}; tuning needs at least {need} "
            f"({MIN_SCORED_PER_HALF} in each half)"
        )
    return q_ref, int(idx[idx.size // 2])


class _Scorer:
    """Runs filter + estimator on the whole log and scores the tuning half (cached)."""

    def __init__(
        self,
        log: ImuLog,
        estimator: str,
        q_ref: np.ndarray,
        split: int,
        r: Mapping[str, list[float]],
        options: Mapping[str, Any],
    ) -> None:
        self.log = log
        self.estimator = estimator
        self.q_ref = q_ref
        self.split = split
        self.r = r
        self.options = dict(options)
        self.cache: dict[tuple[tuple[str, float | None], ...], Rmse] = {}
        self.align: bool | None = None

    def overrides(self, setting: Mapping[str, float | None]) -> dict[str, dict[str, Any]]:
        out: dict[str, dict[str, Any]] = {}
        for sensor in self.log.sensors():
            c = setting.get(sensor)
            if c is None:
                out[sensor] = {"enabled": False}
            else:
                out[sensor] = {"r": list(self.r[sensor]), "cutoff_hz": float(c)}
        return out

    def quaternions(self, setting: Mapping[str, float | None] | None) -> np.ndarray:
        """The estimate for a noise-model setting, or for the thesis preset (None)."""
        if setting is None:
            src = filter_log(self.log, preset="thesis").log
        elif all(setting.get(s) is None for s in self.log.sensors()):
            src = self.log
        else:
            src = filter_log(self.log, preset="noise-model", overrides=self.overrides(setting)).log
        res = estimate_attitude(src, self.estimator, "raw", **self.options)
        if self.align is None:
            self.align = not res.params.get("mag", False)
        return res.q

    def _rmse(self, q: np.ndarray, part: slice) -> Rmse:
        mv = None if self.log.movement is None else self.log.movement[part]
        e = attitude_errors(q[part], self.q_ref[part], mv, align_heading=bool(self.align))
        return Rmse(
            e.total_rmse_deg,
            e.heading_rmse_deg,
            e.inclination_rmse_deg,
            e.n_used,
            e.heading_aligned,
        )

    def tune_rmse(self, setting: Mapping[str, float | None]) -> Rmse:
        key = tuple(sorted(setting.items()))
        if key not in self.cache:
            self.cache[key] = self._rmse(self.quaternions(setting), slice(0, self.split))
        return self.cache[key]

    def score(self, label: str, setting: Mapping[str, float | None] | None) -> SettingScore:
        q = self.quaternions(setting)
        return SettingScore(
            label=label,
            setting=None if setting is None else dict(setting),
            overrides=None if setting is None else self.overrides(setting),
            tune=self._rmse(q, slice(0, self.split)),
            held_out=self._rmse(q, slice(self.split, None)),
            full=self._rmse(q, slice(None)),
        )


# ------------------------------------------------------------------------------- search


def _coordinate_descent(
    scorer: _Scorer,
    sensors: tuple[str, ...],
    cutoffs: tuple[float, ...],
    metric: str,
    report: Callable[[], None],
) -> tuple[dict[str, float | None], list[GridPoint], int]:
    """Minimize the tuning-half error one sensor at a time; returns (setting, grid, passes).

    Along each sensor's line the best candidate is taken (ties: no filter, then the highest
    cutoff) when it lowers the current error by more than MIN_GAIN.
    """
    current: dict[str, float | None] = dict.fromkeys(scorer.log.sensors())
    best_value = scorer.tune_rmse(current).value(metric)
    # tie-break order: no filter first, then from the mildest (highest) cutoff down
    candidates: tuple[float | None, ...] = (None, *sorted(cutoffs, reverse=True))
    grid: list[GridPoint] = []
    passes = 0
    for pass_index in range(MAX_PASSES):
        passes += 1
        changed = False
        for sensor in sensors:
            pick, pick_value = current[sensor], best_value
            for c in candidates:
                trial = {**current, sensor: c}
                r = scorer.tune_rmse(trial)
                report()
                grid.append(GridPoint(pass_index, sensor, c, dict(trial), r))
                v = r.value(metric)
                if math.isfinite(v) and v < pick_value:
                    pick, pick_value = c, v
            if pick != current[sensor] and pick_value < (1.0 - MIN_GAIN) * best_value:
                current[sensor] = pick
                best_value = pick_value
                changed = True
        if not changed:
            break
    return current, grid, passes


# ------------------------------------------------------------------------------ verdict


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


# --------------------------------------------------------------------------------- API


def tune_filter_for_attitude(
    log: ImuLog,
    estimator: str = "imulab",
    sensors: Sequence[str] = ("acc", "gyr", "mag"),
    cutoffs_hz: Sequence[float] | None = None,
    metric: str = "total",
    progress: ProgressCallback | None = None,
    **options: Any,
) -> TuningResult:
    """Search the per-sensor filter cutoff that minimizes the attitude error against the reference.

    Parameters
    ----------
    log : ImuLog
        Needs acc, gyr and q_ref (mag for 9-axis estimates); movement is used when present.
    estimator : str
        One of :data:`imulab.core.attitude.ESTIMATORS`.
    sensors : sequence of "acc", "gyr", "mag"
        Sensors whose filter is searched (those absent from the log are ignored); the log's other
        sensors stay unfiltered.
    cutoffs_hz : sequence of float, optional
        The -3 dB cutoffs to try, Hz, each in (0, fs / 2]; default :func:`default_cutoffs`.
        "No filter" is always tried too.
    metric : "total", "heading" or "inclination"
        The RMSE minimized (BROAD's metric).
    progress : callable, optional
        Called with the fraction done (0..1]; returning False stops with
        :class:`imulab.core.kalman.Cancelled`.
    **options
        Estimator options, passed to :func:`imulab.core.attitude.estimate_attitude`.

    Returns
    -------
    TuningResult

    Raises
    ------
    InputError
        No reference, fewer than 2 x MIN_SCORED_PER_HALF scored samples, an unknown estimator,
        sensor or metric, a cutoff outside (0, fs / 2], or a log the estimator cannot run on.
    """
    if not isinstance(log, ImuLog):
        raise InputError(f"log: expected an ImuLog, got {type(log).__name__}")
    if estimator not in ESTIMATORS:
        raise InputError(f"unknown estimator {estimator!r}; choose from {', '.join(ESTIMATORS)}")
    if metric not in METRICS:
        raise InputError(f"unknown metric {metric!r}; choose from {', '.join(METRICS)}")
    for s in sensors:
        if s not in SENSORS:
            raise InputError(f"sensors: unknown sensor {s!r}; expected some of {SENSORS}")
    tuned = tuple(s for s in SENSORS if s in sensors and s in log.sensors())
    if not tuned:
        raise InputError(
            f"sensors: none of {tuple(sensors)} is in this log (it has {log.sensors()})"
        )
    q_ref, split = _split_halves(log)
    fs = float(log.rate)
    cutoffs = _check_cutoffs(cutoffs_hz, fs)

    r_values: dict[str, list[float]] = {}
    r_source: dict[str, str] = {}
    for s in tuned:
        r_values[s], r_source[s] = _reference_r(np.asarray(log.sensor(s), dtype=float), fs)
    scorer = _Scorer(log, estimator, q_ref, split, r_values, options)

    expected = 2 + MAX_PASSES * len(tuned) * (len(cutoffs) + 1) + 3
    done = [0]

    def report() -> None:
        done[0] += 1
        if progress is not None and progress(min(done[0] / expected, 0.99)) is False:
            raise Cancelled(f"cancelled after {done[0]} trials")

    setting, grid, passes = _coordinate_descent(scorer, tuned, cutoffs, metric, report)
    n_trials = len(scorer.cache)
    no_filter = scorer.score("no filter", dict.fromkeys(log.sensors()))
    report()
    best = no_filter if all(c is None for c in setting.values()) else scorer.score("tuned", setting)
    report()
    thesis: SettingScore | None = None
    thesis_error: str | None = None
    try:
        thesis = scorer.score("thesis preset", None)
    except InputError as exc:  # e.g. a constant axis: the thesis's R would be 0
        thesis_error = str(exc)
    report()
    verdict = _verdict(
        estimator, metric, tuned, cutoffs, best, no_filter, thesis, grid, float(log.t[split])
    )
    if progress is not None:
        progress(1.0)
    return TuningResult(
        estimator=estimator,
        metric=metric,
        sensors=tuned,
        fs=fs,
        cutoffs_hz=cutoffs,
        setting=dict(setting),
        overrides=scorer.overrides(setting),
        best=best,
        no_filter=no_filter,
        thesis=thesis,
        grid=tuple(grid),
        split_index=split,
        split_time_s=float(log.t[split]),
        n_trials=n_trials,
        passes=passes,
        r_source=r_source,
        verdict=verdict,
        thesis_error=thesis_error,
    )


def best_for_attitude_overrides(
    log: ImuLog, estimator: str = "imulab", **kwargs: Any
) -> dict[str, dict[str, Any]]:
    """The "best for attitude" filter of a log with a reference, as ``filter_log`` overrides.

    Runs :func:`tune_filter_for_attitude` (same keyword arguments) and returns its ``overrides``:
    use them as ``filter_log(log, preset="noise-model", overrides=...)``. The setting is the one
    tuned on the first half of the scored samples, the same one whose held-out score the
    verdict reports.
    """
    return tune_filter_for_attitude(log, estimator, **kwargs).overrides
