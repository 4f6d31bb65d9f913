"""Plausibility of a user's unit override: the magnitudes it gives must be ones a sensor can read.

A unit chosen by hand in the upload's mapping (``{"units": {"gyr": "rad/s"}}``) that contradicts
the data (a log in deg/s read as rad/s turns 200 deg/s into 11,000 deg/s) is refused with a
message naming the sensor, the unit and the magnitude it gave, instead of being stored silently.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from imulab.core.log import ImuLog
from imulab.core.rows import row_norms
from imulab.errors import InputError

#: Plausible range of the median norm per sensor after conversion to SI (acc m/s^2, gyr rad/s,
#: mag uT): gravity dominates an accelerometer (0.2 g .. 16 g covers still and moving logs), no
#: MEMS gyroscope reads beyond 4000 deg/s, the Earth's field is 25 to 65 uT (0.5 to 5000 uT
#: leaves room for indoor fields and disturbances). The unit each figure is printed in follows.
PLAUSIBLE: dict[str, tuple[float, float, str, float]] = {
    "acc": (0.2 * 9.80665, 16 * 9.80665, "m/s^2", 1.0),
    "gyr": (0.0, np.deg2rad(4000.0), "deg/s", float(np.rad2deg(1.0))),
    "mag": (0.5, 5000.0, "uT", 1.0),
}


def median_norm(samples: np.ndarray) -> float:
    """The median Euclidean norm of (n, 3) samples over their finite rows (NaN when none)."""
    norms = row_norms(samples)
    norms = norms[np.isfinite(norms)]
    return float(np.median(norms)) if norms.size else float("nan")


def check_unit_override(log: ImuLog, mapping: Mapping[str, Any] | None) -> None:
    """Raise InputError when a unit the mapping overrides gives an implausible magnitude.

    Parameters
    ----------
    log : ImuLog
        The log read with ``mapping`` (SI units).
    mapping : mapping or None
        The upload's mapping; only its ``"units"`` entries are checked.
    """
    overrides = dict((mapping or {}).get("units") or {})
    for group, unit in overrides.items():
        samples = log.sensor(group) if group in PLAUSIBLE else None
        if samples is None:
            continue
        low, high, shown, factor = PLAUSIBLE[group]
        norm = median_norm(samples)
        if np.isfinite(norm) and not low <= norm <= high:
            raise InputError(
                f"the {group} unit {unit!r} makes the median {group} magnitude "
                f"{norm * factor:.4g} {shown}, outside what a sensor reads "
                f"({low * factor:.4g} to {high * factor:.4g} {shown}); check the unit"
            )
