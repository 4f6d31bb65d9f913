"""``"thesis-ekf"``: Watson's 2013 quaternion + gyro-bias EKF, the estimator of the thesis.

Runs in C (csrc/src/ekf_thesis.c; docs/algorithms.md, "Thesis EKF"), faithful to his tuning.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from imulab import _core
from imulab.core.estimators._arrays import c64
from imulab.core.estimators.registry import Estimator, Option
from imulab.core.log import ImuLog
from imulab.errors import InputError

OPTIONS = (
    Option("q_bias", 0.2, "", "process noise of the gyro-bias states (Watson's tuning)"),
    Option("q_quat", 0.0, "", "process noise of the quaternion states"),
    Option("r_acc", 5e5, "", "accelerometer measurement noise (Watson's tuning)"),
    Option("r_mag", 1e7, "", "magnetometer measurement noise (Watson's tuning)"),
    Option("p0", 1e8, "", "initial state variance"),
    Option("init", "identity", "", '"identity" (Watson\'s start) or "sample" (first sample)'),
)


def run(
    log: ImuLog, mag: np.ndarray | None, options: Mapping[str, Any]
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """q (n, 4) and gyro bias (n, 3) rad/s of the thesis EKF, and the parameters it ran with."""
    init = options.get("init", "identity")
    if init not in ("identity", "sample"):
        raise InputError(f"thesis-ekf: init must be 'identity' or 'sample', got {init!r}")
    params = {o.name: float(options.get(o.name, o.default)) for o in OPTIONS if o.name != "init"}
    q = np.empty((log.n, 4))
    bias = np.empty((log.n, 3))
    try:
        _core.ekf_thesis(
            c64(log.acc),
            c64(log.gyr),
            None if mag is None else c64(mag),
            1.0 / log.rate,
            c64(log.t),
            q,
            bias,
            init_from_sample=(init == "sample"),
            **params,
        )
    except ValueError as exc:  # bad parameter value or timestamps: the user's input
        raise InputError(f"thesis-ekf: {exc}") from None
    return q, bias, {**params, "init": init}


ESTIMATORS = (
    Estimator(
        name="thesis-ekf",
        label="thesis EKF",
        description="Watson 2013, the thesis's quaternion + gyro-bias EKF",
        options=OPTIONS,
        axes=(6, 9),
        online=True,
        run=run,
    ),
)
