"""Tuning presets of the random-walk filter and the one resolution of a sensor's q, r, p0.

:func:`thesis_tuning` is the thesis's own arithmetic (R = diag(sigma) and Q = diag(sigma /
sqrt(2 n - 1)) from the Allan deviation at tau0); :func:`noise_model_tuning` takes R from the
white-noise fit and Q from a cutoff frequency through the steady-state gain.
:func:`resolve_tuning` turns a log, a preset and per-sensor overrides into the q, r, p0 every
caller filters with (``filter_log``, the dashboard's window preview, the CLI).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from imulab.core.allan import allan_deviation
from imulab.core.kalman.checks import _check_fs, _per_axis, _samples_2d
from imulab.core.kalman.steady import lambda_for_cutoff, steady_state
from imulab.core.log import SENSORS, ImuLog
from imulab.core.noise import fit_noise
from imulab.core.noise_floor import second_difference_noise
from imulab.errors import InputError

#: The thesis's state standard deviations for P0 = diag(d^2) (thesis section 2.5, step 4).
THESIS_STATE_STD = {"acc": 0.001, "gyr": 0.08, "mag": 0.09}
#: The thesis characterised each sensor on 90 % of its samples (9 of the 10 in its Table 1).
THESIS_FRACTION_NUM, THESIS_FRACTION_DEN = 9, 10
#: Default cutoff of the noise-model preset, Hz, capped at DEFAULT_CUTOFF_FRACTION * fs.
DEFAULT_CUTOFF_HZ = 20.0
DEFAULT_CUTOFF_FRACTION = 0.25


@dataclass(frozen=True)
class FilterPreset:
    """One entry of the filter-preset registry (what the CLI, the API and the page offer).

    Attributes:
        name: the value callers pass ("thesis", ...).
        label: a short name for a menu.
        description: one sentence on where R and Q come from.
        needs_reference: only offered for logs with a reference orientation.
        search: a search over cutoffs against the reference (the service runs it as a job;
            :func:`filter_log` does not take it).
    """

    name: str
    label: str
    description: str
    needs_reference: bool = False
    search: bool = False


FILTER_PRESETS = (
    FilterPreset(
        "thesis",
        "thesis",
        "R = Allan deviation at tau0, Q = R / sqrt(2 n - 1) (the thesis's arithmetic)",
    ),
    FilterPreset(
        "noise-model",
        "noise model",
        "R = N^2 fs from the Allan fit, Q from the cutoff (default min(20 Hz, fs / 4))",
    ),
    FilterPreset("none", "none (raw)", "unfiltered unless q (or a cutoff) and r are given"),
    FilterPreset(
        "best-for-attitude",
        "best for attitude (search, all sensors)",
        "the cutoff per sensor that minimizes the attitude error against the reference",
        needs_reference=True,
        search=True,
    ),
)
"""The filter presets, in menu order: the one list every layer reads."""

PRESETS = tuple(p.name for p in FILTER_PRESETS if not p.search)
"""Presets a filter run resolves directly (:func:`resolve_tuning`, ``filter_log``)."""

DEFAULT_PRESET = "thesis"

OVERRIDE_KEYS = ("preset", "q", "r", "cutoff_hz", "enabled")
"""Keys of one sensor's override; None values count as absent."""

#: ``base(sensor, preset)``: the preset's own (q, r, p0) per axis for a sensor (cacheable).
BaseTuning = Callable[[str, str], tuple[np.ndarray, np.ndarray, np.ndarray]]


@dataclass(frozen=True)
class SensorTuning:
    """The tuning one sensor triad is filtered with (random-walk model), per axis.

    Attributes:
        preset: the preset it came from.
        q: (k,) process noise variance per step, unit^2.
        r: (k,) measurement noise variance, unit^2.
        p0: (k,) initial variance, unit^2.
        k_ss: (k,) steady-state gain.
        lag_samples: (k,) steady-state lag, samples.
        cutoff_hz: (k,) -3 dB frequency, Hz (inf above Nyquist).
    """

    preset: str
    q: np.ndarray
    r: np.ndarray
    p0: np.ndarray
    k_ss: np.ndarray
    lag_samples: np.ndarray
    cutoff_hz: np.ndarray


@dataclass(frozen=True)
class Tuning:
    """Noise parameters for the random-walk filter of one sensor triad.

    Attributes:
        r: (k, k) diagonal measurement noise covariance, unit^2 (the thesis preset puts a
            deviation here: that is its arithmetic, docs/algorithms.md, "Kalman filter").
        q: (k, k) diagonal process noise covariance per step, unit^2.
        p0: (k, k) diagonal initial covariance, unit^2.
        preset: "thesis" or "noise-model".
        k_ss: (k,) steady-state gain, see :func:`steady_state`.
        lag_samples: (k,) steady-state lag, samples.
        cutoff_hz: (k,) -3 dB frequency, Hz.
    """

    r: np.ndarray
    q: np.ndarray
    p0: np.ndarray
    preset: str
    k_ss: np.ndarray
    lag_samples: np.ndarray
    cutoff_hz: np.ndarray


def thesis_sigma(samples: Any) -> tuple[np.ndarray, np.ndarray, int]:
    """The thesis's Allan figures: sigma and sigma_err per axis from 90 % of the samples.

    sigma is the overlapping Allan deviation at the shortest cluster (m = 1, tau = tau0) of the
    first n_used = floor(9 n / 10) samples, sqrt(sum (y_{i+1} - y_i)^2 / (2 (n_used - 1))) (which
    does not depend on fs), and sigma_err = sigma / sqrt(2 n_used - 1) (thesis section 2.5,
    step 3; docs/algorithms.md, "Kalman filter"). On the thesis's Table 1 this gives the
    printed 0.170533, 0.107733, 0.655225 and 0.041360, 0.026129, 0.158915 (the thesis truncates
    to 6 decimals).

    Returns
    -------
    sigma, sigma_err : (k,) arrays in the unit of the samples
    n_used : int
    """
    y = _samples_2d(samples)
    n_used = y.shape[0] * THESIS_FRACTION_NUM // THESIS_FRACTION_DEN
    if n_used < 2:
        raise InputError(
            f"samples: the thesis preset needs at least 3 samples (90 % of them >= 2), "
            f"got {y.shape[0]}"
        )
    d = np.diff(y[:n_used], axis=0)
    sigma = np.sqrt(np.sum(d * d, axis=0) / (2.0 * (n_used - 1)))
    sigma_err = sigma / math.sqrt(2.0 * n_used - 1.0)
    return sigma, sigma_err, n_used


def _tuning(r: np.ndarray, q: np.ndarray, p0: np.ndarray, preset: str, fs: float) -> Tuning:
    k_ss, lag, cutoff = steady_state(q, r, fs)
    return Tuning(
        r=np.diag(r),
        q=np.diag(q),
        p0=np.diag(p0),
        preset=preset,
        k_ss=np.asarray(k_ss),
        lag_samples=np.asarray(lag),
        cutoff_hz=np.asarray(cutoff),
    )


def thesis_tuning(samples: Any, fs: float, sensor: str) -> Tuning:
    """The thesis's tuning of one sensor triad ("thesis" preset, docs/algorithms.md).

    R = diag(sigma), Q = diag(sigma_err) from :func:`thesis_sigma`, P0 = diag(d^2) with the
    thesis's state deviation d = 0.001 (acc), 0.08 (gyr), 0.09 (mag). R holds a deviation, not a
    variance: that is the thesis's arithmetic, kept as is. Its consequence: lambda = Q / R =
    1 / sqrt(2 n_used - 1) on every axis, so the gain depends only on the log's length.

    Parameters
    ----------
    samples : (n, k) array
        The sensor's samples (n >= 3).
    fs : float
        Sample rate, Hz (only used for the reported cutoff).
    sensor : "acc", "gyr" or "mag"
    """
    if sensor not in THESIS_STATE_STD:
        raise InputError(f"sensor: expected one of {tuple(THESIS_STATE_STD)}, got {sensor!r}")
    fs = _check_fs(fs)
    sigma, sigma_err, _ = thesis_sigma(samples)
    if (sigma <= 0).any():
        raise InputError(f"{sensor}: a constant axis has zero Allan deviation; R would be 0")
    d = THESIS_STATE_STD[sensor]
    return _tuning(sigma, sigma_err, np.full(sigma.size, d * d), "thesis", fs)


def default_cutoff_hz(fs: float) -> float:
    """Default cutoff of the noise-model preset: min(20 Hz, fs / 4).

    20 Hz sits above the bandwidth of body and vehicle motion (mostly below 10 Hz), so the filter
    removes sensor noise without the attitude penalty measured for the thesis preset's 2.6 Hz
    low-pass (docs/algorithms.md); fs / 4 keeps it clear of Nyquist at low sample rates.
    """
    fs = _check_fs(fs)
    return min(DEFAULT_CUTOFF_HZ, DEFAULT_CUTOFF_FRACTION * fs)


def _axis_values(value: Any, k: int) -> np.ndarray | None:
    if value is None:
        return None
    arr = np.asarray(value, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(k, float(arr))
    return arr


def noise_model_tuning(
    samples: Any,
    fs: float,
    cutoff_hz: float | None = None,
    lam: float | None = None,
    noise: Any = None,
) -> Tuning:
    """Tuning from the sensor's Allan noise model ("noise-model" preset, docs/algorithms.md).

    R = N^2 fs + 3 Q_quant^2 fs^2 per axis (the white-noise and quantization variance of one
    sample, from :func:`imulab.core.noise.fit_noise` of the overlapping Allan deviation); the
    process noise is the user's knob: Q = lambda R with lambda from ``lam`` or from the requested
    -3 dB ``cutoff_hz`` (:func:`lambda_for_cutoff`; default :func:`default_cutoff_hz`).
    P0 = R (the variance of x_0 = y_0).

    The Allan fit describes the sensor only on a static log: on a moving one the motion dominates
    the deviation (and may be read as white noise, giving far too large an R). Fit a static
    recording of the same sensor and pass it as ``noise``. When the fit cannot identify white
    noise at all (typical of a moving log), R falls back to :func:`second_difference_noise`.

    Parameters
    ----------
    samples : (n, k) array
        The sensor's samples.
    fs : float
        Sample rate, Hz.
    cutoff_hz : float, optional
        Requested -3 dB frequency, Hz (0 < cutoff <= fs / 2). Ignored when ``lam`` is given.
    lam : float, optional
        Q / R directly (> 0).
    noise : NoiseParameters, optional
        A fit already made for these samples (skips the Allan analysis).
    """
    fs = _check_fs(fs)
    y = _samples_2d(samples)
    k = y.shape[1]
    if noise is None:
        noise = fit_noise(allan_deviation(y, fs))
    white = _axis_values(noise.white, k)
    if white is None or white.shape != (k,) or not np.isfinite(white).all() or (white <= 0).any():
        r = second_difference_noise(y)
        if not (np.isfinite(r).all() and (r > 0).all()):
            raise InputError(
                "white noise not identifiable from this log and its samples do not vary at all; "
                "the noise-model preset needs it for R: give r"
            )
    else:
        quant = _axis_values(noise.quantization, k)
        r = white * white * fs
        if quant is not None:
            r = r + 3.0 * np.nan_to_num(quant) ** 2 * fs * fs
    if lam is not None:
        lam_arr = _per_axis(lam, k, "lam", positive=True)
    else:
        fc = default_cutoff_hz(fs) if cutoff_hz is None else cutoff_hz
        lam_arr = np.full(k, lambda_for_cutoff(fc, fs))
    return _tuning(r, lam_arr * r, r.copy(), "noise-model", fs)


def preset_base(
    samples: np.ndarray, fs: float, sensor: str, preset: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The preset's own (q, r, p0) per axis for one sensor's (n, k) samples.

    "thesis": :func:`thesis_tuning`; "noise-model": :func:`noise_model_tuning` at its default
    cutoff (R from the Allan fit; the costly part, worth caching per dataset).
    """
    if preset == "thesis":
        tun = thesis_tuning(samples, fs, sensor)
    elif preset == "noise-model":
        try:
            tun = noise_model_tuning(samples, fs)
        except InputError as exc:
            raise InputError(f"{sensor}: {exc}") from None
    else:
        raise InputError(f"preset {preset!r} has no tuning of its own")
    return (
        np.ascontiguousarray(np.diag(tun.q)),
        np.ascontiguousarray(np.diag(tun.r)),
        np.ascontiguousarray(np.diag(tun.p0)),
    )


def sensor_preset(preset: str, override: Mapping[str, Any] | None) -> str:
    """The preset of one sensor: its override's ``"preset"`` when given, else ``preset``."""
    return (override or {}).get("preset") or preset


def log_preset_base(
    log: ImuLog, sensor: str, preset: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """:func:`preset_base` of one sensor of ``log``. A held channel (``log.updates``, e.g. a
    magnetometer slower than the IMU) has its noise model fitted on its own updates and rate
    (``ImuLog.own_samples``): its repeated values are not samples of its noise."""
    samples, rate = log.sensor(sensor), log.rate
    if preset == "noise-model" and sensor in log.updates:
        samples, rate = log.own_samples(sensor)
    return preset_base(_samples_2d(samples, name=sensor), _check_fs(rate), sensor, preset)


def _clean_override(sensor: str, override: Mapping[str, Any] | None) -> dict[str, Any]:
    """The override without None values; InputError for unknown keys or q with cutoff_hz."""
    clean = {k: v for k, v in (override or {}).items() if v is not None}
    unknown = set(clean) - set(OVERRIDE_KEYS)
    if unknown:
        raise InputError(
            f"overrides[{sensor!r}]: unknown keys {sorted(unknown)}; "
            f"expected {sorted(OVERRIDE_KEYS)}"
        )
    if "q" in clean and "cutoff_hz" in clean:
        raise InputError(f"overrides[{sensor!r}]: give q or cutoff_hz, not both")
    return clean


def _resolve_sensor(
    sensor: str,
    k: int,
    fs: float,
    preset: str,
    cutoff_hz: float | None,
    override: dict[str, Any],
    base: BaseTuning,
) -> SensorTuning | None:
    """One sensor's tuning (see :func:`resolve_tuning`); None when it stays unfiltered."""
    where = f"overrides[{sensor!r}]"
    fc = override.get("cutoff_hz", cutoff_hz)
    r_given = (
        _per_axis(override["r"], k, f"{where}['r']", positive=True) if "r" in override else None
    )
    if preset == "none":
        if r_given is None:
            return None
        if "q" not in override and fc is None:
            raise InputError(f"{where}: preset 'none' needs q or cutoff_hz with r")
        q, r, p0 = np.zeros(k), r_given, r_given.copy()
    elif preset == "thesis":
        q, r, p0 = base(sensor, preset)
        r = r if r_given is None else r_given
    else:  # noise-model: the preset's R, Q from the cutoff
        r = base(sensor, preset)[1] if r_given is None else r_given
        q, p0 = np.zeros(k), r.copy()
        fc = default_cutoff_hz(fs) if fc is None else fc
    if "q" in override:
        q = _per_axis(override["q"], k, f"{where}['q']", positive=False)
    elif fc is not None:
        q = lambda_for_cutoff(float(fc), fs) * r
    k_ss, lag, cutoff = steady_state(q, r, fs)
    return SensorTuning(
        preset=preset,
        q=np.ascontiguousarray(q, dtype=np.float64),
        r=np.ascontiguousarray(r, dtype=np.float64),
        p0=np.ascontiguousarray(p0, dtype=np.float64),
        k_ss=np.asarray(k_ss),
        lag_samples=np.asarray(lag),
        cutoff_hz=np.asarray(cutoff),
    )


def resolve_tuning(
    log: ImuLog,
    preset: str = DEFAULT_PRESET,
    overrides: Mapping[str, Mapping[str, Any] | None] | None = None,
    cutoff_hz: float | None = None,
    *,
    sensors: tuple[str, ...] | None = None,
    base: BaseTuning | None = None,
) -> dict[str, SensorTuning | None]:
    """The q, r, p0 (and the steady state they give) of every sensor of ``log``.

    The one resolution every caller filters with: ``filter_log``, the dashboard's window
    preview and, through ``filter_log``, the CLI. Per sensor, in order:

    1. the sensor's preset: its override's ``"preset"`` or ``preset``; ``"enabled": False``
       leaves it unfiltered (None);
    2. r: the override's r, else the preset's ("none": only sensors given r are filtered);
    3. q: the override's q, else lambda(cutoff) r when a cutoff applies (the override's
       ``cutoff_hz``, the call's ``cutoff_hz``, for "noise-model" its default), else the
       preset's q; p0 is the preset's (the thesis's d^2; r for the other presets).

    Parameters
    ----------
    log : ImuLog
    preset : one of :data:`PRESETS`
    overrides : {sensor: {"preset", "q", "r", "cutoff_hz", "enabled"}}, optional
        q and r are a number or k numbers (unit^2); q and cutoff_hz exclude each other.
    cutoff_hz : float, optional
        -3 dB frequency, Hz, for every sensor without its own.
    sensors : names to resolve (default: every sensor of the log).
    base : callable, optional
        ``base(sensor, preset) -> (q, r, p0)`` of the preset (default :func:`preset_base` on
        the log's samples); the dashboard passes a per-dataset cache.

    Returns
    -------
    {sensor: SensorTuning or None (unfiltered)}
    """
    if preset not in PRESETS:
        raise InputError(f"preset: expected one of {PRESETS}, got {preset!r}")
    overrides = dict(overrides or {})
    for name in overrides:
        if name not in SENSORS:
            raise InputError(f"overrides: unknown sensor {name!r}; expected one of {SENSORS}")
    fs = _check_fs(log.rate)

    def own(sensor: str, name: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return log_preset_base(log, sensor, name)

    out: dict[str, SensorTuning | None] = {}
    for sensor in sensors if sensors is not None else log.sensors():
        override = _clean_override(sensor, overrides.get(sensor))
        chosen = sensor_preset(preset, override)
        if chosen not in PRESETS:
            raise InputError(f"preset: expected one of {PRESETS}, got {chosen!r}")
        if not override.get("enabled", True):
            out[sensor] = None
            continue
        k = _samples_2d(log.sensor(sensor), name=sensor, check_finite=False).shape[1]
        out[sensor] = _resolve_sensor(sensor, k, fs, chosen, cutoff_hz, override, base or own)
    return out
