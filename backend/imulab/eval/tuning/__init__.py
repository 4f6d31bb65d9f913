"""Tune the pre-filter for attitude against a reference (docs/algorithms.md, "Kalman filter").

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
  filtered by ``filter_log(preset="thesis")``; docs/algorithms.md: its 2.6 Hz low-pass on a
  BROAD trial makes a good estimator several times worse).
- 6-axis estimates (no magnetometer) are measured with the constant heading offset removed, as
  ``imulab evaluate`` does, fitted separately on each half and on the whole log.
"""

from imulab.eval.tuning.results import (
    MAX_CUTOFF_NYQUIST_FRACTION,
    MAX_PASSES,
    METRICS,
    MIN_CUTOFF_HZ,
    MIN_GAIN,
    MIN_SCORED_PER_HALF,
    POINTS_PER_DECADE,
    SAME_WITHIN,
    SENSOR_NAMES,
    GridPoint,
    Rmse,
    SettingScore,
    TuningResult,
)
from imulab.eval.tuning.search import (
    best_for_attitude_overrides,
    default_cutoffs,
    tune_filter_for_attitude,
)

__all__ = [
    "MAX_CUTOFF_NYQUIST_FRACTION",
    "MAX_PASSES",
    "METRICS",
    "MIN_CUTOFF_HZ",
    "MIN_GAIN",
    "MIN_SCORED_PER_HALF",
    "POINTS_PER_DECADE",
    "SAME_WITHIN",
    "SENSOR_NAMES",
    "GridPoint",
    "Rmse",
    "SettingScore",
    "TuningResult",
    "best_for_attitude_overrides",
    "default_cutoffs",
    "tune_filter_for_attitude",
]
