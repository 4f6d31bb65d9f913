"""What the cutoff search returns (RMSEs, scored settings, the grid, the result); its constants."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from imulab.core.jsonable import jsonable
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
