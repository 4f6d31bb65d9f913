"""``"madgwick"``: Madgwick's filter from the ``ahrs`` package (bench extra)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from imulab.core.estimators._arrays import c64
from imulab.core.estimators.registry import Estimator, Option
from imulab.core.log import ImuLog
from imulab.core.quaternion import from_axis_angle, qmul
from imulab.errors import MissingDependency

#: Madgwick's beta used by the BROAD benchmark's published results (results_madgwick_*.json).
MADGWICK_BETA = 0.12

# ahrs.filters.Madgwick's earth frame is x north, y west, z up (NWU; checked on a known
# orientation in tests/core/test_attitude.py): q_ENU = q_z(+90 deg) * q_NWU.
_NWU_TO_ENU = from_axis_angle([0.0, 0.0, 1.0], np.pi / 2)

OPTIONS = (Option("beta", MADGWICK_BETA, "", "gradient-descent gain (BROAD's published 0.12)"),)


def run(
    log: ImuLog, mag: np.ndarray | None, options: Mapping[str, Any]
) -> tuple[np.ndarray, None, dict[str, Any]]:
    """q (n, 4) wxyz sensor -> ENU of Madgwick's filter with gain ``beta``."""
    # lazy: ahrs is an optional dependency (the bench extra); without it only this estimator fails
    try:
        from ahrs.filters import Madgwick
    except ImportError:
        raise MissingDependency("estimator 'madgwick'", "ahrs", "bench") from None
    beta = float(options.get("beta", MADGWICK_BETA))
    kw: dict[str, Any] = {"gyr": c64(log.gyr), "acc": c64(log.acc)}
    if mag is not None:
        kw["mag"] = c64(mag)
    m = Madgwick(frequency=float(log.rate), gain=beta, **kw)
    return qmul(_NWU_TO_ENU, np.asarray(m.Q, dtype=np.float64)), None, {"beta": beta}


ESTIMATORS = (
    Estimator(
        name="madgwick",
        label="Madgwick",
        description="Madgwick's gradient-descent filter (the ahrs package)",
        options=OPTIONS,
        axes=(6, 9),
        online=True,
        run=run,
        requires="ahrs",
    ),
)
