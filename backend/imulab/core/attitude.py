"""Attitude estimation from an IMU log: one entry point over several estimators.

``estimate_attitude(log, estimator=..., input=...)`` runs

- ``"thesis-ekf"``: Watson's 2013 quaternion + gyro-bias EKF, the estimator of the thesis
  (csrc/src/ekf_thesis.c; ALGORITHMS.md section 6), faithful to his tuning;
- ``"imulab"`` / ``"imulab-offline"``: imulab's own estimator, real-time and forward-backward
  (:func:`imulab.core.ahrs.run_ahrs`);
- ``"vqf"`` / ``"vqf-offline"``: VQF (Laidig & Seel 2023), real-time (``VQF.updateBatch``) and
  offline (``offlineVQF``) variants, default parameters (the
  ``vqf`` package of the ``bench`` extra);
- ``"madgwick"``: Madgwick's filter (the ``ahrs`` package of the ``bench`` extra);

on the raw signals, or on the signals filtered (``"filtered"``) or smoothed (``"smoothed"``) by
:func:`imulab.core.kalman.filter_log` with a preset. Every result follows imulab's convention:
Hamilton wxyz quaternions rotating sensor-frame vectors into ENU (x east, y north, z up); 9-axis
estimates have their y axis on magnetic north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from imulab.core.log import ImuLog
from imulab.core.quaternion import euler_zyx, from_axis_angle, qmul, qnormalize
from imulab.errors import InputError

ESTIMATORS = ("thesis-ekf", "imulab", "imulab-offline", "vqf", "vqf-offline", "madgwick")
INPUTS = ("raw", "filtered", "smoothed")

#: Madgwick's beta used by the BROAD benchmark's published results (results_madgwick_*.json).
MADGWICK_BETA = 0.12

_THESIS_OPTIONS = ("q_bias", "q_quat", "r_acc", "r_mag", "p0", "init")


@dataclass(frozen=True)
class AttitudeResult:
    """An attitude estimate.

    Attributes:
        q: (n, 4) unit quaternions, Hamilton wxyz, sensor -> ENU.
        estimator: which estimator ran (one of ``ESTIMATORS``).
        input: "raw", "filtered" or "smoothed".
        euler_deg: (n, 3) roll, pitch, yaw in degrees (ZYX intrinsic, ALGORITHMS.md section 1).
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


def _c64(a: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(a, dtype=np.float64)


def _run_thesis_ekf(
    log: ImuLog, mag: np.ndarray | None, options: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    from imulab import _core

    unknown = set(options) - set(_THESIS_OPTIONS)
    if unknown:
        raise InputError(
            f"thesis-ekf: unknown option(s) {sorted(unknown)}; expected {list(_THESIS_OPTIONS)}"
        )
    init = options.get("init", "identity")
    if init not in ("identity", "sample"):
        raise InputError(f"thesis-ekf: init must be 'identity' or 'sample', got {init!r}")
    params = {
        "q_bias": float(options.get("q_bias", 0.2)),
        "q_quat": float(options.get("q_quat", 0.0)),
        "r_acc": float(options.get("r_acc", 5e5)),
        "r_mag": float(options.get("r_mag", 1e7)),
        "p0": float(options.get("p0", 1e8)),
    }
    n = log.n
    q = np.empty((n, 4))
    bias = np.empty((n, 3))
    try:
        _core.ekf_thesis(
            _c64(log.acc),  # type: ignore[arg-type]
            _c64(log.gyr),  # type: ignore[arg-type]
            None if mag is None else _c64(mag),
            1.0 / log.rate,
            _c64(log.t),
            q,
            bias,
            init_from_sample=(init == "sample"),
            **params,
        )
    except ValueError as exc:  # bad parameter value or timestamps: the user's input
        raise InputError(f"thesis-ekf: {exc}") from None
    return q, bias, {**params, "init": init}


def _run_vqf(
    log: ImuLog, mag: np.ndarray | None, online: bool, options: dict[str, Any]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    try:
        import vqf
    except ImportError:
        raise InputError(
            "estimator 'vqf' needs the vqf package: pip install 'imulab[bench]' "
            "(or pip install vqf)"
        ) from None
    gyr, acc = _c64(log.gyr), _c64(log.acc)  # type: ignore[arg-type]
    ts = 1.0 / log.rate
    if online:
        f = vqf.VQF(ts, **options) if options else vqf.VQF(ts)
        out = f.updateBatch(gyr, acc, None if mag is None else _c64(mag))
    else:
        out = vqf.offlineVQF(gyr, acc, None if mag is None else _c64(mag), ts, options or None)
    q = np.asarray(out["quat9D" if mag is not None else "quat6D"], dtype=np.float64)
    # VQF already uses imulab's convention (wxyz, sensor -> ENU, 9D y axis on magnetic north):
    # tests/core/test_attitude.py checks it on a known orientation.
    return (
        q,
        np.asarray(out["bias"], dtype=np.float64),
        {"variant": "online" if online else "offline", **options},
    )


# ahrs.filters.Madgwick's earth frame is x north, y west, z up (NWU; checked on a known
# orientation in tests/core/test_attitude.py): q_ENU = q_z(+90 deg) * q_NWU.
_NWU_TO_ENU = from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)


def _run_madgwick(
    log: ImuLog, mag: np.ndarray | None, options: dict[str, Any]
) -> tuple[np.ndarray, None, dict[str, Any]]:
    try:
        from ahrs.filters import Madgwick
    except ImportError:
        raise InputError(
            "estimator 'madgwick' needs the ahrs package: pip install 'imulab[bench]' "
            "(or pip install ahrs)"
        ) from None
    beta = float(options.get("beta", MADGWICK_BETA))
    kw: dict[str, Any] = {"gyr": _c64(log.gyr), "acc": _c64(log.acc)}  # type: ignore[arg-type]
    if mag is not None:
        kw["mag"] = _c64(mag)
    m = Madgwick(frequency=float(log.rate), gain=beta, **kw)
    q = qmul(_NWU_TO_ENU, np.asarray(m.Q, dtype=np.float64))
    return q, None, {"beta": beta}


def _params_from_log_noise(log: ImuLog) -> Any:
    """AhrsParams whose rest thresholds follow this log's own white noise.

    The gyro and accelerometer noise densities come from the motion-robust second-difference
    noise floor of the log itself (sigma^2 per sample, N = sigma / sqrt(fs)), so the estimator
    needs no datasheet and no separate static recording; pass ``params`` to override (for
    example ``imulab.core.ahrs.params_from_noise`` with the Allan fit of a static log).
    """
    from imulab.core.ahrs import params_from_noise
    from imulab.core.noise import second_difference_noise

    def density(x: np.ndarray | None) -> np.ndarray | None:
        if x is None or x.shape[0] < 3:
            return None
        n = np.sqrt(second_difference_noise(np.asarray(x, dtype=np.float64)) / float(log.rate))
        return n if bool(np.all(np.isfinite(n)) and np.all(n > 0)) else None

    return params_from_noise(density(log.acc), density(log.gyr))


def _run_imulab(
    log: ImuLog, mag: np.ndarray | None, offline: bool, options: dict[str, Any]
) -> tuple[np.ndarray, None, dict[str, Any]]:
    try:
        from imulab.core.ahrs import run_ahrs
    except ImportError as exc:
        raise InputError(f"estimator 'imulab' is not available in this build: {exc}") from None
    params = options.get("params")
    if params is None and options.get("noise_thresholds", True):
        params = _params_from_log_noise(log)
    q = run_ahrs(
        _c64(log.acc),  # type: ignore[arg-type]
        _c64(log.gyr),  # type: ignore[arg-type]
        None if mag is None else _c64(mag),
        float(log.rate),
        params=params,
        offline=offline,
    )
    return np.asarray(q, dtype=np.float64), None, {"offline": offline, "params": repr(params)}


def estimate_attitude(
    log: ImuLog,
    estimator: str = "thesis-ekf",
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
        One of ``ESTIMATORS``.
    input : str
        "raw" (the log's signals), "filtered" (the Kalman filter of ``filter_preset``) or
        "smoothed" (its forward-backward RTS smoother), see :func:`imulab.core.kalman.filter_log`.
    filter_preset : str
        Preset for filtered / smoothed input: "thesis", "noise-model" or "none".
    mag : bool
        Use the magnetometer when the log has one (9-axis); False forces 6-axis.
    **options
        Estimator options: thesis-ekf ``q_bias, q_quat, r_acc, r_mag, p0`` (Watson's defaults
        0.2, 0, 5e5, 1e7, 1e8) and ``init`` ("identity", Watson's start, or "sample"); vqf the
        VQF parameters by name; madgwick ``beta`` (default 0.12, BROAD's); imulab ``params``
        (an AhrsParams; by default its rest thresholds follow the log's own white noise, see
        ``_params_from_log_noise``) and ``noise_thresholds`` (False: the fixed C defaults).

    Returns
    -------
    AttitudeResult

    Raises
    ------
    InputError
        No gyroscope or accelerometer, a non-finite sample, an unknown estimator / input /
        option, or an optional estimator package that is not installed.
    """
    if estimator not in ESTIMATORS:
        raise InputError(f"unknown estimator {estimator!r}; choose from {', '.join(ESTIMATORS)}")
    if input not in INPUTS:
        raise InputError(f"unknown input {input!r}; choose from {', '.join(INPUTS)}")
    if not (isinstance(log.rate, (int, float)) and math.isfinite(log.rate) and log.rate > 0):
        raise InputError(f"rate: expected a finite sample rate > 0 Hz, got {log.rate}")
    _check_signals(log, mag)
    run_params: dict[str, Any] = {}
    src = log
    if input != "raw":
        from imulab.core.kalman import filter_log

        run = filter_log(log, preset=filter_preset, smooth=(input == "smoothed"))
        src = run.log
        run_params["filter"] = {"preset": filter_preset, "params": run.params}
        _check_signals(src, mag)
    use_mag = bool(mag) and src.mag is not None
    m = src.mag if use_mag else None

    bias: np.ndarray | None
    if estimator == "thesis-ekf":
        q, bias, p = _run_thesis_ekf(src, m, options)
    elif estimator in ("vqf", "vqf-offline"):
        q, bias, p = _run_vqf(src, m, estimator == "vqf", options)
    elif estimator == "madgwick":
        unknown = set(options) - {"beta"}
        if unknown:
            raise InputError(f"madgwick: unknown option(s) {sorted(unknown)}; expected ['beta']")
        q, bias, p = _run_madgwick(src, m, options)
    else:
        unknown = set(options) - {"params", "noise_thresholds"}
        if unknown:
            raise InputError(
                f"{estimator}: unknown option(s) {sorted(unknown)}; "
                "expected ['params', 'noise_thresholds']"
            )
        q, bias, p = _run_imulab(src, m, estimator == "imulab-offline", options)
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
