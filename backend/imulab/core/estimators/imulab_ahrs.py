"""``"imulab"`` / ``"imulab-offline"``: imulab's own estimator (:func:`imulab.core.ahrs.run_ahrs`).

Real time, or forward-backward (offline). By default its rest thresholds follow the log's own
white noise (:func:`params_from_log_noise`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from imulab.core.ahrs import AhrsParams, params_from_noise, run_ahrs
from imulab.core.estimators._arrays import c64
from imulab.core.estimators.registry import Estimator, Option
from imulab.core.log import ImuLog
from imulab.core.noise_floor import second_difference_noise

OPTIONS = (
    Option("params", None, "", "an AhrsParams (default: rest thresholds from the log's noise)"),
    Option(
        "noise_thresholds", True, "", "derive the rest thresholds from the log's own white noise"
    ),
)


def params_from_log_noise(log: ImuLog) -> AhrsParams:
    """AhrsParams whose rest thresholds follow this log's own white noise.

    The gyro and accelerometer noise densities come from the motion-robust second-difference
    noise floor of the log itself (sigma^2 per sample, N = sigma / sqrt(fs)), so the estimator
    needs no datasheet and no separate static recording; pass ``params`` to override (for
    example ``imulab.core.ahrs.params_from_noise`` with the Allan fit of a static log).
    """

    def density(x: np.ndarray | None) -> np.ndarray | None:
        if x is None or x.shape[0] < 3:
            return None
        n = np.sqrt(second_difference_noise(np.asarray(x, dtype=np.float64)) / float(log.rate))
        return n if bool(np.all(np.isfinite(n)) and np.all(n > 0)) else None

    return params_from_noise(density(log.acc), density(log.gyr))


def _runner(offline: bool) -> Any:
    def run(
        log: ImuLog, mag: np.ndarray | None, options: Mapping[str, Any]
    ) -> tuple[np.ndarray, None, dict[str, Any]]:
        params = options.get("params")
        if params is None and options.get("noise_thresholds", True):
            params = params_from_log_noise(log)
        q = run_ahrs(
            c64(log.acc),
            c64(log.gyr),
            None if mag is None else c64(mag),
            float(log.rate),
            params=params,
            offline=offline,
        )
        return np.asarray(q, dtype=np.float64), None, {"offline": offline, "params": repr(params)}

    return run


ESTIMATORS = (
    Estimator(
        name="imulab",
        label="imulab (modern)",
        description="imulab's estimator: inclination in a quasi-inertial frame, heading only "
        "about the vertical, gyro bias at rest",
        options=OPTIONS,
        axes=(6, 9),
        online=True,
        run=_runner(offline=False),
    ),
    Estimator(
        name="imulab-offline",
        label="imulab offline",
        description="imulab's estimator forward, backward and forward again (zero lag)",
        options=OPTIONS,
        axes=(6, 9),
        online=False,
        run=_runner(offline=True),
    ),
)
