"""``"vqf"`` / ``"vqf-offline"``: VQF (Laidig & Seel 2023) from the ``vqf`` package (bench extra).

Real time (``VQF.updateBatch``) and offline (``offlineVQF``), default parameters; options are
VQF's own parameter names. VQF already uses imulab's convention (wxyz, sensor -> ENU, 9D y axis
on magnetic north): tests/core/test_attitude.py checks it on a known orientation.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from imulab.core.estimators._arrays import c64
from imulab.core.estimators.registry import Estimator
from imulab.core.log import ImuLog
from imulab.errors import MissingDependency


def _vqf_module() -> Any:
    # lazy: vqf is an optional dependency (the bench extra); without it only this estimator fails
    try:
        import vqf
    except ImportError:
        raise MissingDependency("estimator 'vqf'", "vqf", "bench") from None
    return vqf


def _runner(online: bool) -> Any:
    def run(
        log: ImuLog, mag: np.ndarray | None, options: Mapping[str, Any]
    ) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
        vqf = _vqf_module()
        gyr, acc, m = c64(log.gyr), c64(log.acc), None if mag is None else c64(mag)
        ts = 1.0 / log.rate
        opts = dict(options)
        if online:
            out = (vqf.VQF(ts, **opts) if opts else vqf.VQF(ts)).updateBatch(gyr, acc, m)
        else:
            out = vqf.offlineVQF(gyr, acc, m, ts, opts or None)
        q = np.asarray(out["quat9D" if mag is not None else "quat6D"], dtype=np.float64)
        variant = {"variant": "online" if online else "offline", **opts}
        return q, np.asarray(out["bias"], dtype=np.float64), variant

    return run


def _entry(name: str, label: str, description: str, online: bool) -> Estimator:
    return Estimator(
        name=name,
        label=label,
        description=description,
        options=(),
        axes=(6, 9),
        online=online,
        run=_runner(online=online),
        requires="vqf",
        open_options=True,
    )


ESTIMATORS = (
    _entry(
        "vqf", "VQF (real time)", "VQF (Laidig & Seel 2023), real time, default parameters", True
    ),
    _entry(
        "vqf-offline",
        "VQF offline",
        "VQF's offline (forward-backward) variant, default parameters",
        False,
    ),
)
