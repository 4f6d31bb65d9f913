"""The cutoff search: score settings on the tuning and held-out halves, coordinate descent."""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

from imulab.core.attitude import ESTIMATORS, estimate_attitude
from imulab.core.kalman import Cancelled, filter_log, noise_model_tuning, thesis_sigma
from imulab.core.log import SENSORS, ImuLog
from imulab.errors import InputError
from imulab.eval.metrics import attitude_errors, clean_quaternions
from imulab.eval.tuning.results import (
    MAX_CUTOFF_NYQUIST_FRACTION,
    MAX_PASSES,
    METRICS,
    MIN_CUTOFF_HZ,
    MIN_GAIN,
    MIN_SCORED_PER_HALF,
    POINTS_PER_DECADE,
    GridPoint,
    Rmse,
    SettingScore,
    TuningResult,
)
from imulab.eval.tuning.verdict import _verdict

ProgressCallback = Callable[[float], Any]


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
    moving = None if log.movement is None else np.asarray(log.movement).astype(bool)
    if moving is not None and moving.any():  # a log that never moves is scored whole, as the
        scored &= moving  # RMSE table scores it (eval.metrics.attitude_errors)
    else:
        moving = None
    idx = np.nonzero(scored)[0]
    need = 2 * MIN_SCORED_PER_HALF
    if idx.size < need:
        what = "a valid reference and movement" if moving is not None else "a valid reference"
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


def _check_request(
    log: ImuLog, estimator: str, sensors: Sequence[str], metric: str
) -> tuple[str, ...]:
    """The sensors to tune (those of ``sensors`` the log has, in SENSORS order), checked."""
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
    return tuned


def _reporter(progress: ProgressCallback | None, expected: int) -> Callable[[], None]:
    """A callable counting trials: reports done / expected (at most 0.99), raises Cancelled."""
    done = [0]

    def report() -> None:
        done[0] += 1
        if progress is not None and progress(min(done[0] / expected, 0.99)) is False:
            raise Cancelled(f"cancelled after {done[0]} trials")

    return report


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
    tuned = _check_request(log, estimator, sensors, metric)
    q_ref, split = _split_halves(log)
    fs = float(log.rate)
    cutoffs = _check_cutoffs(cutoffs_hz, fs)

    r_values: dict[str, list[float]] = {}
    r_source: dict[str, str] = {}
    for s in tuned:
        r_values[s], r_source[s] = _reference_r(np.asarray(log.sensor(s), dtype=float), fs)
    scorer = _Scorer(log, estimator, q_ref, split, r_values, options)

    report = _reporter(progress, 2 + MAX_PASSES * len(tuned) * (len(cutoffs) + 1) + 3)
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
