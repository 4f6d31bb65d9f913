"""Datasheet figures against a dataset's noise fit: the page's datasheet lines and verdicts.

A spec is the mapping of ``imulab batch --spec`` (:mod:`imulab.core.spec`): per sensor and term a
maximum in a datasheet unit. The conversion to SI happens here, in Python, once: the page sends
the figures as typed and receives each limit in the unit of its Allan plot (the SI unit of the
stored samples), the fitted value per axis in the datasheet's unit, and the verdict per axis.

The simulator's presets (:mod:`imulab.sim.presets`) are offered as datasheets: their white noise
density and bias instability in the units a datasheet quotes them in.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from imulab.core.spec import UNITS, Limit, parse_spec
from imulab.sim.presets import PRESETS

#: The flat Allan deviation of bias instability B is this factor times B (sqrt(2 ln 2 / pi)).
BIAS_FLOOR_FACTOR = math.sqrt(2.0 * math.log(2.0) / math.pi)
#: The datasheet units the preset datasheets are written in: sensor -> term -> unit.
PRESET_UNITS = {
    "gyr": {"white": "deg/s/sqrt(Hz)", "bias_instability": "deg/h"},
    "acc": {"white": "ug/sqrt(Hz)", "bias_instability": "mg"},
}
_AXES = ("x", "y", "z")


def preset_specs() -> dict[str, dict[str, Any]]:
    """Per simulator preset (except ``ideal``), a spec mapping with its datasheet figures.

    Each value is the preset's own figure (its SI value divided by the datasheet unit's factor),
    rounded to 4 significant digits: ``{"mpu6050": {"gyr": {"white": {"max": 0.005, "unit":
    "deg/s/sqrt(Hz)"}, ...}, ...}}``.
    """
    out: dict[str, dict[str, Any]] = {}
    for name, model in PRESETS.items():
        if name == "ideal":
            continue
        spec: dict[str, Any] = {}
        for sensor, terms in PRESET_UNITS.items():
            errors = model.triad(sensor)
            entries = {}
            for term, unit in terms.items():
                si = float(getattr(errors, term))
                factor = UNITS[sensor][term][1][unit.lower()]
                entries[term] = {"max": float(f"{si / factor:.4g}"), "unit": unit}
            spec[sensor] = entries
        out[name] = {"description": model.description, "spec": spec}
    return out


def unit_choices() -> dict[str, dict[str, dict[str, Any]]]:
    """Per sensor and term, the SI unit imulab reports and the datasheet units accepted."""
    return {
        sensor: {
            term: {"si_unit": si, "units": sorted(factors)} for term, (si, factors) in t.items()
        }
        for sensor, t in UNITS.items()
    }


def _fitted(allan: Mapping[str, Any], limit: Limit) -> list[float | None]:
    """The fitted value of the limit's term per axis (SI), None where not identified."""
    sensor = allan.get("sensors", {}).get(limit.sensor)
    if sensor is None:
        return []
    values = sensor.get("params", {}).get(limit.term) or []
    return [None if v is None or not math.isfinite(v) else float(v) for v in values]


def _line(limit: Limit) -> dict[str, Any] | None:
    """How the limit is drawn on the Allan plot (SI): sigma = N / sqrt(tau), or the flat floor."""
    if limit.term == "white":
        return {"kind": "slope-1/2", "sigma_at_1s": limit.max_si}
    if limit.term == "bias_instability":
        return {"kind": "flat", "sigma": BIAS_FLOOR_FACTOR * limit.max_si}
    return None


def check(spec: Mapping[str, Any], allan: Mapping[str, Any]) -> dict[str, Any]:
    """Verdicts of ``spec`` against a dataset's Allan answer (``GET .../allan``).

    Returns
    -------
    {"limits": [{"sensor", "term", "value", "unit" (as given), "max_si", "si_unit",
    "fitted_si" (per axis), "fitted" (per axis, in ``unit``), "pass" (per axis: true, false or
    null when the term was not identified), "line" (the Allan plot line, SI, or null)}],
    "pass": true when every judged axis passes, false when one fails, null when none was judged,
    "missing": sensors of the spec the dataset does not have}.
    """
    limits = parse_spec(spec)
    rows: list[dict[str, Any]] = []
    missing = sorted({lim.sensor for lim in limits} - set(allan.get("sensors", {})))
    for limit in limits:
        fitted = _fitted(allan, limit)
        factor = limit.max_si / limit.value
        rows.append(
            {
                "sensor": limit.sensor,
                "term": limit.term,
                "value": limit.value,
                "unit": limit.unit,
                "max_si": limit.max_si,
                "si_unit": limit.si_unit,
                "fitted_si": fitted,
                "fitted": [None if v is None else v / factor for v in fitted],
                "pass": [limit.verdict(v) for v in fitted],
                "line": _line(limit),
            }
        )
    judged = [p for row in rows for p in row["pass"] if p is not None]
    overall = None if not judged else all(judged)
    return {"limits": rows, "pass": overall, "missing": missing, "axes": list(_AXES)}
