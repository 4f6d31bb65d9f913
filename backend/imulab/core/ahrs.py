"""imulab's modern attitude estimator ("imulab" and "imulab-offline"), numpy facade.

The estimator runs in the C core (csrc/src/ahrs.c, design in csrc/include/imucore/ahrs.h):

- the gyroscope minus the bias estimate is integrated exactly into a quasi-inertial frame;
- inclination comes from the accelerometer low-passed *in that quasi-inertial frame* (a
  2nd-order Butterworth with time constant ``tau_acc``), where linear accelerations average out,
  after Laidig & Seel's VQF (Information Fusion 91, 2023);
- heading is a rotation about the earth vertical only, driven by the horizontal magnetometer
  direction (``tau_mag``); it cannot tilt roll or pitch. Samples whose field norm or dip leave
  their running references are rejected; a new field is accepted after it stays consistent for
  ``mag_new_time`` seconds of rotation;
- the magnetometer's lag behind the gyroscope (``mag_delay``, its output filter) is compensated
  to first order with the gyro; :func:`estimate_mag_delay` measures it from the IMU alone;
- magnetic disturbances: besides the norm and dip gates, the magnetometer is rejected while its
  heading disagrees with the gyro-propagated heading (``mag_head_th``, with a time limit); the
  heading gain is a Kalman gain that grows with the rotation rate and through rejections
  (``mag_gyr_ref``), capped (``tau_mag_min``) so that re-acquisition does not jump; a magnet
  attached to the sensor (a hard-iron offset that appears and stays) is found by a sphere fit of
  the rejected field and becomes the new offset once it explains the field (``mag_hi_tau``);
- the gyro bias is the running mean of the gyroscope at rest (rest thresholds derived from the
  white noise densities, e.g. an Allan fit) and, in motion without strong linear acceleration,
  follows the inclination and heading correction rates with time constant ``bias_tau_motion``
  while the bias is uncertain, more slowly once a rest has pinned it down;
- ``offline=True`` runs forward, backward on the time-reversed signals from the forward end state,
  forward again from the backward end state, and averages the last two estimates (both
  converged; their low-pass lags have opposite signs). Those two passes use the slower heading
  time constant ``tau_mag_offline``: they start converged, and the gyro carries the heading
  known from the other end of the log.

Quaternions are Hamilton, scalar first (w, x, y, z), sensor -> ENU earth frame.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace

import numpy as np

from imulab import _core
from imulab.core.units import GRAVITY
from imulab.errors import InputError

__all__ = [
    "AhrsParams",
    "AhrsResult",
    "FLAG_MAG_DISTURBED",
    "FLAG_MAG_NEW_FIELD",
    "FLAG_REST",
    "estimate_mag_delay",
    "params_from_noise",
    "run_ahrs",
    "run_ahrs_full",
]

FLAG_REST = 1
FLAG_MAG_DISTURBED = 2
FLAG_MAG_NEW_FIELD = 4

_DEG = math.pi / 180.0


@dataclass(frozen=True)
class AhrsParams:
    """Parameters of the estimator, in physical units and independent of the sample rate.

    Mirrors ``imu_ahrs_params_default`` of csrc/include/imucore/ahrs.h (a test checks they match).

    Attributes:
        tau_acc: s, time constant of the inclination correction (accelerometer low-pass in the
            quasi-inertial frame).
        tau_acc_rest: s, inclination time constant while at rest, where there is no linear
            acceleration (0 = keep ``tau_acc``).
        tau_mag: s, time constant of the heading correction.
        gyr_noise: rad/s/sqrt(Hz), gyro white noise density (Allan N). Default: MPU-6050
            datasheet, 0.005 deg/s/sqrt(Hz).
        acc_noise: m/s^2/sqrt(Hz), accelerometer white noise density. Default: MPU-6050, 400
            ug/sqrt(Hz).
        rest_k: rest when the RMS deviation of gyro and accelerometer from their rest low-pass is
            below ``rest_k`` times the white noise RMS at the sample rate (sqrt(3 fs) N).
        rest_gyr_floor: rad/s, lower bound of the gyro rest threshold (vibration, quantization).
        rest_acc_floor: m/s^2, lower bound of the accelerometer rest threshold.
        rest_tau: s, low-pass time constant of the rest detector.
        rest_min_time: s, the deviations must stay below threshold this long.
        bias_tau_rest: s, slowest time constant of the at-rest bias mean (it starts as a running
            mean over the current rest).
        bias_tau_motion: s, time constant of the bias estimation in motion while the bias is
            uncertain (0 = off). In motion the inclination (and heading) correction rates,
            rotated into the sensor frame, measure the bias error.
        bias_sigma_init: rad/s, bias uncertainty at the start (1 sigma).
        bias_sigma_motion: rad/s, once the bias variance ``var`` is below this squared (a rest
            has pinned it down), motion updates slow down by ``var / (var + sigma^2)``.
        bias_drift: rad/s/sqrt(s), bias random walk: how fast the uncertainty grows again.
        bias_mag: 0 or 1, heading corrections also feed the motion bias estimate (the
            component about the earth vertical is unobservable from gravity).
        bias_acc_th: m/s^2, motion bias updates only while the RMS accelerometer deviation from
            its rest low-pass is below this (no strong linear acceleration).
        bias_max: rad/s, bias clip; a gyro low-pass above it means motion. 10 deg/s covers the
            turn-on bias of uncalibrated consumer MEMS (MPU-6050 class: up to +-20 deg/s).
        mag_norm_th: relative field norm deviation accepted (0.1 = 10 %).
        mag_dip_th: rad, dip angle deviation accepted.
        mag_ref_tau: s, the norm and dip references follow an undisturbed field this slowly.
        mag_new_time: s, a consistent new field is accepted after this much rotation time.
        mag_new_min_gyr: rad/s, rotation rate needed to count toward ``mag_new_time``.
        mag_delay: s, how much the magnetometer lags the gyroscope (its output filter); the
            field is advanced to first order with the gyro, m(t) = m(t - d) - d w x m.
            :func:`estimate_mag_delay` measures it from a log with rotation (no reference
            needed); see also ``mag_delay_auto``.
        mag_delay_auto: 0 or 1, learn the lag while running, over undisturbed samples, and use
            it instead of ``mag_delay`` once identified (10 s of data with enough rotation);
            causal, so the forward estimator stays real-time. The offline mode uses the whole
            first pass's estimate for its other two passes. ``AhrsResult.mag_delay`` reports it.
        mag_gyr_ref: rad/s, 0 = a constant heading gain 1/``tau_mag``. Otherwise the heading gain
            is the Kalman gain of a heading variance that grows at (1 + (|w| / mag_gyr_ref)^2)
            times its at-rest rate (gyro scale errors act in rotation) and keeps growing while
            the magnetometer is rejected, so the heading converges faster in fast rotation and
            after a long rejection; 1/``tau_mag`` in the steady state at rest.
        tau_mag_min: s, shortest heading time constant (gain cap): a re-acquisition after a long
            rejection turns the heading smoothly instead of jumping.
        mag_head_th: rad, 0 = off. Reject the magnetometer while its heading disagrees with the
            gyro-propagated one by more than this (low-passed over ``mag_head_tau``, scaled by
            the heading standard deviation relative to its steady state): catches disturbances
            that leave the field norm and dip alone.
        mag_head_tau: s, low-pass time constant of that disagreement.
        mag_reject_max: s, longest rejection by disagreement; after it the magnetometer is
            trusted again (the gyro may be the one that is wrong).
        rest_bias_th: rad/s, 0 = off. A candidate rest whose gyro low-pass is further than this
            plus 3 bias sigmas from the bias estimate is a slow steady rotation, not a rest.
        rest_kalman: 0 or 1. 1: the at-rest bias update weighs each rest against the bias
            already known (gain var / (var + N^2 fs)) instead of restarting a running mean at
            every rest, so a short or spurious rest cannot replace a good estimate.
        mag_hi_tau: s, 0 = off. Window of a sphere fit of the raw field that finds a hard-iron
            offset carried with the sensor (a magnet attached to it). While the field is
            rejected, an offset (the fit's centre, or none) whose corrected field has the
            reference norm and dip for ``mag_hi_time`` seconds becomes the new offset.
        mag_hi_time: s, how long that offset must explain the field before it is adopted.
        rest_clip: 0 = off. A rest-detector deviation beyond ``rest_clip`` times its threshold
            restarts that low-pass and is clipped there, so that short rests right after fast
            motion are detected within about ``rest_tau`` ln(rest_clip^2) seconds.
        mag_lin_ref: m/s^2, 0 = off (with ``mag_gyr_ref`` > 0). The heading measurement variance
            grows by (RMS linear acceleration / mag_lin_ref)^2. Off by default: it did not
            generalize across the BROAD trials in cross-validation.
        tau_mag_offline: s, 0 = ``tau_mag``. Heading time constant of the offline mode's
            backward and last forward passes, which start converged: a slower gain averages the
            magnetometer's motion-dependent heading errors longer while the gyro carries the
            heading the other side of the log knows.
    """

    tau_acc: float = 3.0
    tau_acc_rest: float = 0.5
    tau_mag: float = 20.0
    gyr_noise: float = 0.005 * _DEG
    acc_noise: float = 400e-6 * GRAVITY
    rest_k: float = 3.0
    rest_gyr_floor: float = 0.2 * _DEG
    rest_acc_floor: float = 0.05
    rest_tau: float = 0.5
    rest_min_time: float = 1.5
    bias_tau_rest: float = 10.0
    bias_tau_motion: float = 30.0
    bias_sigma_init: float = 0.5 * _DEG
    bias_sigma_motion: float = 0.02 * _DEG
    bias_drift: float = 1e-5
    bias_mag: float = 1.0
    bias_acc_th: float = 1.0
    bias_max: float = 10.0 * _DEG
    mag_norm_th: float = 0.1
    mag_dip_th: float = 10.0 * _DEG
    mag_ref_tau: float = 20.0
    mag_new_time: float = 20.0
    mag_new_min_gyr: float = 20.0 * _DEG
    mag_delay: float = 0.0
    mag_delay_auto: float = 1.0
    mag_gyr_ref: float = 2.0
    tau_mag_min: float = 1.0
    mag_head_th: float = 10.0 * _DEG
    mag_head_tau: float = 1.0
    mag_reject_max: float = 60.0
    rest_bias_th: float = 0.0
    rest_kalman: float = 1.0
    mag_hi_tau: float = 5.0
    mag_hi_time: float = 5.0
    rest_clip: float = 3.0
    mag_lin_ref: float = 0.0
    tau_mag_offline: float = 40.0

    def as_dict(self) -> dict[str, float]:
        """The fields as {name: float}, the form the C binding takes."""
        return {k: float(v) for k, v in asdict(self).items()}


@dataclass(frozen=True)
class AhrsResult:
    """Output of :func:`run_ahrs_full`.

    Attributes:
        q: (n, 4) wxyz, sensor -> ENU.
        bias: (n, 3) rad/s, gyro bias estimate (offline: mean of the backward and last forward
            passes).
        rest: (n,) bool, rest detected (offline: flags of the last forward pass).
        mag_disturbed: (n,) bool, magnetometer rejected (all False in 6-axis mode).
        mag_new_field: (n,) bool, a new field reference was accepted at this sample.
        mag_delay: s, the magnetometer lag: with ``params.mag_delay_auto`` the estimate over the
            whole (first, offline) pass, else ``params.mag_delay``.
        params: the parameters used.
        offline: whether the forward-backward mode ran.
    """

    q: np.ndarray
    bias: np.ndarray
    rest: np.ndarray
    mag_disturbed: np.ndarray
    mag_new_field: np.ndarray
    mag_delay: float
    params: AhrsParams
    offline: bool


def params_from_noise(
    acc_noise: float | np.ndarray | None,
    gyr_noise: float | np.ndarray | None,
    base: AhrsParams | None = None,
) -> AhrsParams:
    """Parameters whose rest thresholds follow the sensor's own white noise.

    Parameters
    ----------
    acc_noise : float or (3,) array or None
        Accelerometer white noise density, m/s^2/sqrt(Hz) (the Allan fit's ``white``); per-axis
        values are combined as their RMS. None keeps the default.
    gyr_noise : float or (3,) array or None
        Gyroscope white noise density, rad/s/sqrt(Hz). None keeps the default.
    base : AhrsParams, optional
        Parameters to start from (default ``AhrsParams()``).

    Returns
    -------
    AhrsParams
    """
    p = base if base is not None else AhrsParams()
    changes: dict[str, float] = {}
    for name, value in (("acc_noise", acc_noise), ("gyr_noise", gyr_noise)):
        if value is None:
            continue
        arr = np.asarray(value, dtype=float).ravel()
        if arr.size not in (1, 3):
            raise InputError(f"{name}: expected a float or 3 per-axis values, got {arr.size}")
        if not np.all(np.isfinite(arr)) or np.any(arr <= 0):
            raise InputError(f"{name}: noise densities must be finite and > 0, got {arr.tolist()}")
        changes[name] = float(np.sqrt(np.mean(arr**2)))
    return replace(p, **changes)


#: Largest |component| of acc, gyr or mag accepted (IMU_AHRS_MAX_ABS in csrc/.../ahrs.h).
MAX_ABS_COMPONENT = 1e100


def _check_sensor(x: object, name: str, n: int | None) -> np.ndarray:
    arr = np.asarray(x, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3:
        raise InputError(f"{name}: expected shape (n, 3), got {arr.shape}")
    if n is not None and arr.shape[0] != n:
        raise InputError(f"{name}: expected {n} rows like acc, got {arr.shape[0]}")
    if not np.isfinite(arr.sum()):  # one pass in the common case; locate the row only on error
        bad = ~np.isfinite(arr).all(axis=1)
        if bad.any():
            raise InputError(f"{name}: non-finite value at row {int(np.argmax(bad))}")
    if arr.size and np.abs(arr).max() > MAX_ABS_COMPONENT:
        row = int(np.argmax((np.abs(arr) > MAX_ABS_COMPONENT).any(axis=1)))
        raise InputError(
            f"{name}: value beyond {MAX_ABS_COMPONENT:g} at row {row} (check the units or the file)"
        )
    return np.ascontiguousarray(arr)


def estimate_mag_delay(
    acc: np.ndarray,
    gyr: np.ndarray,
    mag: np.ndarray,
    fs: float,
    params: AhrsParams | None = None,
) -> float:
    """How much the magnetometer lags the gyroscope, from a log with rotation (s).

    No reference is needed. A field measured with a lag d, rotated into the earth frame with the
    gyro/accelerometer orientation, wobbles by d R (w x m) as the sensor turns; the lag is the
    least-squares fit of that term to the earth-frame field, both high-passed (first order, 0.5
    s), accumulated in C during one forward pass (``imu_ahrs_mag_delay``). Returns 0.0 when the
    log has too little rotation to identify it (RMS of the high-passed w x m below 0.1 rad/s
    times |m|); clipped to 0.1 s.

    Parameters
    ----------
    acc, gyr, mag : (n, 3) arrays
        m/s^2, rad/s and the field in any unit.
    fs : float
        Sample rate, Hz.
    params : AhrsParams, optional
        Parameters of the pass (the fit uses the raw field, whatever ``mag_delay`` is).

    Returns
    -------
    float
        The lag in seconds, to pass as ``AhrsParams.mag_delay``.
    """
    p = params if params is not None else AhrsParams()
    if mag is None:
        raise InputError("mag: a magnetometer is needed to measure its lag")
    r = run_ahrs_full(acc, gyr, mag, fs, params=replace(p, mag_delay_auto=1.0))
    return r.mag_delay


def run_ahrs_full(
    acc: np.ndarray,
    gyr: np.ndarray,
    mag: np.ndarray | None,
    fs: float,
    params: AhrsParams | None = None,
    offline: bool = False,
) -> AhrsResult:
    """Estimate the orientation of a log, with the bias estimate and the detector flags.

    Parameters
    ----------
    acc : (n, 3) array
        Specific force, m/s^2 (about +9.81 on the up axis at rest).
    gyr : (n, 3) array
        Angular rate, rad/s.
    mag : (n, 3) array or None
        Magnetic field in any unit (only its direction and norm ratio matter); None = 6-axis
        (heading then drifts with the gyro, starting at 0).
    fs : float
        Sample rate, Hz.
    params : AhrsParams, optional
        Default ``AhrsParams()``.
    offline : bool
        Forward-backward estimate of the whole log (non-causal).

    Returns
    -------
    AhrsResult
    """
    if params is None:
        params = AhrsParams()
    if not isinstance(params, AhrsParams):
        raise InputError(f"params: expected AhrsParams, got {type(params).__name__}")
    if not (isinstance(fs, (int, float)) and math.isfinite(fs) and fs > 0):
        raise InputError(f"fs: expected a finite sample rate > 0 Hz, got {fs!r}")
    a = _check_sensor(acc, "acc", None)
    n = a.shape[0]
    if n < 2:
        raise InputError(f"acc: at least 2 samples needed, got {n}")
    g = _check_sensor(gyr, "gyr", n)
    m = _check_sensor(mag, "mag", n) if mag is not None else None
    q = np.empty((n, 4))
    bias = np.empty((n, 3))
    flags = np.empty(n, dtype=np.uint8)
    try:
        delay = _core.ahrs_run(a, g, m, float(fs), params.as_dict(), bool(offline), q, bias, flags)
    except ValueError as exc:
        raise InputError(f"params: {exc}") from exc
    return AhrsResult(
        q=q,
        bias=bias,
        rest=(flags & FLAG_REST) != 0,
        mag_disturbed=(flags & FLAG_MAG_DISTURBED) != 0,
        mag_new_field=(flags & FLAG_MAG_NEW_FIELD) != 0,
        mag_delay=float(delay),
        params=params,
        offline=bool(offline),
    )


def run_ahrs(
    acc: np.ndarray,
    gyr: np.ndarray,
    mag: np.ndarray | None,
    fs: float,
    params: AhrsParams | None = None,
    offline: bool = False,
) -> np.ndarray:
    """Orientation (n, 4) wxyz, sensor -> ENU; see :func:`run_ahrs_full` for the arguments."""
    return run_ahrs_full(acc, gyr, mag, fs, params=params, offline=offline).q


def default_params_from_core() -> dict[str, float]:
    """The C defaults (``imu_ahrs_params_default``) as {field: float}."""
    d: dict[str, float] = _core.ahrs_defaults()
    return d
