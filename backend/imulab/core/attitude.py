"""Attitude estimation from an IMU log: one entry point over the estimator registry.

``estimate_attitude(log, estimator=..., input=...)`` runs one of the estimators of
:mod:`imulab.core.estimators` (``"imulab"`` by default; ``"thesis-ekf"``, the thesis's EKF;
``"vqf"``, ``"madgwick"`` from optional packages; ...) on the raw signals, or on the signals
filtered (``"filtered"``) or smoothed (``"smoothed"``) by :func:`imulab.core.kalman.filter_log`
with a preset. Every result follows imulab's convention: Hamilton wxyz quaternions rotating
sensor-frame vectors into ENU (x east, y north, z up); 9-axis estimates have their y axis on
magnetic north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imulab.core import estimators as registry
from imulab.core.estimators import DEFAULT_ESTIMATOR
from imulab.core.kalman import filter_log
from imulab.core.log import ImuLog
from imulab.core.quaternion import euler_zyx, qnormalize
from imulab.errors import InputError

ESTIMATORS = registry.names()
"""Names of the registered estimators (:mod:`imulab.core.estimators`), in menu order."""
INPUTS = ("raw", "filtered", "smoothed")


@dataclass(frozen=True)
class AttitudeResult:
    """An attitude estimate.

    Attributes:
        q: (n, 4) unit quaternions, Hamilton wxyz, sensor -> ENU.
        estimator: which estimator ran (one of ``ESTIMATORS``).
        input: "raw", "filtered" or "smoothed".
        euler_deg: (n, 3) roll, pitch, yaw in degrees (ZYX intrinsic, docs/algorithms.md).
        params: what ran: estimator parameters, ``"mag"`` (9-axis or not), the filter run's
            parameters for filtered input.
        t: (n,) time in s (the log's).
        bias: (n, 3) gyro-bias estimate in rad/s where the estimator gives one, else None.
    """

    q: np.ndarray
    estimator: str
    input: str
    euler_deg: np.ndarray
    params: dict[str, Any] = field(default_factory=dict)
    t: np.ndarray | None = None
    bias: np.ndarray | None = None


def _check_signals(log: ImuLog, use_mag: bool) -> None:
    if log.gyr is None:
        raise InputError(
            "this log has no gyroscope: attitude estimation needs gyr_x, gyr_y, gyr_z (rad/s)"
        )
    if log.acc is None:
        raise InputError(
            "this log has no accelerometer: attitude estimation needs acc_x, acc_y, acc_z"
        )
    if log.n < 2:
        raise InputError(f"attitude estimation needs at least 2 samples, got {log.n}")
    sensors = [("acc", log.acc), ("gyr", log.gyr)]
    if use_mag and log.mag is not None:
        sensors.append(("mag", log.mag))
    for name, arr in sensors:
        bad = ~np.isfinite(arr)
        if bad.any():
            row, col = (int(v) for v in np.argwhere(bad)[0])
            raise InputError(f"{name}_{'xyz'[col]}: non-finite value at row {row}")


def estimate_attitude(
    log: ImuLog,
    estimator: str = DEFAULT_ESTIMATOR,
    input: str = "raw",  # noqa: A002 - the public name of the option
    filter_preset: str = "thesis",
    mag: bool = True,
    **options: Any,
) -> AttitudeResult:
    """Estimate the orientation of the sensor over a log.

    Parameters
    ----------
    log : ImuLog
        Needs acc and gyr (rad/s); mag (any unit) for 9-axis estimates.
    estimator : str
        One of ``ESTIMATORS`` (default ``"imulab"``).
    input : str
        "raw" (the log's signals), "filtered" (the Kalman filter of ``filter_preset``) or
        "smoothed" (its forward-backward RTS smoother), see :func:`imulab.core.kalman.filter_log`.
    filter_preset : str
        Preset for filtered / smoothed input: "thesis", "noise-model" or "none".
    mag : bool
        Use the magnetometer when the log has one (9-axis); False forces 6-axis.
    **options
        The estimator's options (its registry entry lists them with units and defaults):
        thesis-ekf ``q_bias, q_quat, r_acc, r_mag, p0`` and ``init``; vqf the VQF parameters by
        name; madgwick ``beta``; imulab ``params`` and ``noise_thresholds``.

    Returns
    -------
    AttitudeResult

    Raises
    ------
    InputError
        No gyroscope or accelerometer, a non-finite sample, an unknown estimator / input /
        option; :class:`imulab.errors.MissingDependency` (an InputError) when the estimator's
        optional package is not installed.
    """
    entry = registry.get(estimator)
    if input not in INPUTS:
        raise InputError(f"unknown input {input!r}; choose from {', '.join(INPUTS)}")
    if not (isinstance(log.rate, (int, float)) and math.isfinite(log.rate) and log.rate > 0):
        raise InputError(f"rate: expected a finite sample rate > 0 Hz, got {log.rate}")
    _check_signals(log, mag)
    entry.check_options(options)
    run_params: dict[str, Any] = {}
    src = log
    if input != "raw":
        run = filter_log(log, preset=filter_preset, smooth=(input == "smoothed"))
        src = run.log
        run_params["filter"] = {"preset": filter_preset, "params": run.params}
        _check_signals(src, mag)
    use_mag = bool(mag) and src.mag is not None
    m = src.mag if use_mag else None

    q, bias, p = entry.run(src, m, options)
    q = qnormalize(q)
    q = np.where(q[:, :1] < 0, -q, q)  # one sign per rotation: w >= 0
    run_params.update(p)
    run_params["mag"] = use_mag
    return AttitudeResult(
        q=q,
        estimator=estimator,
        input=input,
        euler_deg=np.degrees(euler_zyx(q)),
        params=run_params,
        t=log.t,
        bias=bias,
    )
