"""imulab: noise characterization, Kalman filtering and attitude evaluation for low-cost IMUs.

The numeric work runs in a compiled C core (csrc/, imported as ``imulab._core``); this package is
the numpy facade (``imulab.core``), loaders (``imulab.io``), the simulator (``imulab.sim``),
statistics (``imulab.eval``) and the web dashboard (``imulab.service``, ``imulab.api``).

Conventions: SI units inside (s, rad/s, m/s^2; magnetometer in its own unit), quaternions
Hamilton scalar-first (w, x, y, z) rotating sensor-frame vectors into an ENU earth frame.

The public names below are imported lazily, so ``import imulab`` stays cheap and the numeric core
never pulls in the web stack.
"""

from __future__ import annotations

import importlib
from typing import Any

__version__ = "0.1.0"

_EXPORTS = {
    "ImuLog": "imulab.core.log",
    "load": "imulab.io.loader",
    "write_csv": "imulab.io.export",
    "allan_deviation": "imulab.core.allan",
    "AllanResult": "imulab.core.allan",
    "fit_noise": "imulab.core.noise",
    "NoiseParameters": "imulab.core.noise",
    "kalibr_yaml": "imulab.core.kalibr",
    "thesis_tuning": "imulab.core.kalman",
    "noise_model_tuning": "imulab.core.kalman",
    "kalman_filter": "imulab.core.kalman",
    "rts_smooth": "imulab.core.kalman",
    "filter_log": "imulab.core.kalman",
    "estimate_attitude": "imulab.core.attitude",
    "attitude_errors": "imulab.eval.metrics",
    "evaluate_log": "imulab.eval.evaluate",
    "tune_filter_for_attitude": "imulab.eval.tuning",
    "best_for_attitude_overrides": "imulab.eval.tuning",
    "friedman": "imulab.eval.stats",
    "nemenyi": "imulab.eval.stats",
    "batch": "imulab.service.batch",
    "simulate": "imulab.sim",
    "InputError": "imulab.errors",
}

__all__ = ["__version__", *_EXPORTS]


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'imulab' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)


def __dir__() -> list[str]:
    return sorted(__all__)
