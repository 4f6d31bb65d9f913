"""Kalman filtering of IMU sensor triads (docs/algorithms.md, "Kalman filter").

Two models, both with diagonal noise so that every axis is an independent scalar filter running
in C (``csrc/src/kf.c``):

``"random-walk"`` (the thesis's filter)
    x_t = x_{t-1} + w, y_t = x_t + v with Var(w) = q (unit^2 per step), Var(v) = r (unit^2).
    The thesis writes it with 3 x 3 matrices A = C = I and diagonal Q, R, P0; the covariance then
    stays diagonal, so the scalar form is the thesis's filter exactly.
``"constant-velocity"``
    State [x, x_dot] per axis, white acceleration of spectral density q (unit^2/s^3, i.e.
    (unit/s^2)^2/Hz), Q = q [[dt^3/3, dt^2/2], [dt^2/2, dt]], measurement variance r. Tracks a
    ramp with zero steady-state lag.

The first sample initialises the filter (x_0 = y_0, P_0 = p0, the thesis's rule) unless ``x0``
is given. Long logs are filtered in chunks of about a million rows carrying the state, so a
``progress`` callback can report and cancel; the result is bit-identical to one call.

Tuning presets: :func:`thesis_tuning` (the thesis's own arithmetic, R = diag(sigma) and
Q = diag(sigma / sqrt(2 n - 1)) from the Allan deviation at tau0) and
:func:`noise_model_tuning` (R = white-noise variance per sample, Q from a cutoff frequency via
the steady-state gain). :func:`filter_log` applies them to every triad of an
:class:`~imulab.core.log.ImuLog`.
"""

from imulab.core.kalman.checks import MAX_AXES, MODELS, Cancelled, ProgressCallback
from imulab.core.kalman.filters import CHUNK_ROWS, KalmanResult, Model, kalman_filter, rts_smooth
from imulab.core.kalman.log_filter import FilterRun, filter_log
from imulab.core.kalman.presets import (
    DEFAULT_CUTOFF_FRACTION,
    DEFAULT_CUTOFF_HZ,
    DEFAULT_PRESET,
    FILTER_PRESETS,
    PRESETS,
    THESIS_STATE_STD,
    BaseTuning,
    FilterPreset,
    SensorTuning,
    Tuning,
    default_cutoff_hz,
    log_preset_base,
    noise_model_tuning,
    preset_base,
    resolve_tuning,
    sensor_preset,
    thesis_sigma,
    thesis_tuning,
)
from imulab.core.kalman.steady import lambda_for_cutoff, steady_state

__all__ = [
    "BaseTuning",
    "CHUNK_ROWS",
    "DEFAULT_CUTOFF_FRACTION",
    "DEFAULT_CUTOFF_HZ",
    "DEFAULT_PRESET",
    "FILTER_PRESETS",
    "MAX_AXES",
    "MODELS",
    "PRESETS",
    "THESIS_STATE_STD",
    "Cancelled",
    "FilterPreset",
    "FilterRun",
    "KalmanResult",
    "Model",
    "ProgressCallback",
    "SensorTuning",
    "Tuning",
    "default_cutoff_hz",
    "filter_log",
    "kalman_filter",
    "lambda_for_cutoff",
    "noise_model_tuning",
    "log_preset_base",
    "preset_base",
    "resolve_tuning",
    "rts_smooth",
    "sensor_preset",
    "steady_state",
    "thesis_sigma",
    "thesis_tuning",
]
