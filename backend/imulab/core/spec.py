"""Datasheet limits for the noise terms, in the units datasheets use, and the verdict against them.

A spec is a mapping ``sensor -> term -> {"max": value, "unit": unit}`` (the YAML file of
``imulab batch --spec``), for instance::

    gyr:
      white: {max: 0.3, unit: deg/sqrt(h)}          # angle random walk
      bias_instability: {max: 10, unit: deg/h}
    acc:
      white: {max: 120, unit: ug/sqrt(Hz)}          # velocity random walk / noise density
      bias_instability: {max: 0.05, unit: mg}

Terms are the IEEE names of :class:`imulab.core.noise.NoiseParameters` (``quantization``,
``white``, ``bias_instability``, ``random_walk``, ``rate_ramp``), and each limit is converted to
the SI unit imulab reports (rad/s/sqrt(Hz), m/s^2, ...), so that a fitted value is compared in one
unit. A term the fit could not identify has no verdict (None), never a pass.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from imulab.core.units import GRAVITY
from imulab.errors import InputError

_DEG = math.pi / 180.0
_G = GRAVITY
_SQRT_H = 60.0  # sqrt(3600 s)

#: Per sensor and term: the SI unit imulab reports, and datasheet units -> factor to that SI unit.
UNITS: dict[str, dict[str, tuple[str, dict[str, float]]]] = {
    "gyr": {
        "quantization": ("rad", {"rad": 1.0, "deg": _DEG, "urad": 1e-6}),
        "white": (
            "rad/s/sqrt(Hz)",
            {
                "rad/s/sqrt(hz)": 1.0,
                "deg/s/sqrt(hz)": _DEG,
                "deg/h/sqrt(hz)": _DEG / 3600.0,
                "deg/sqrt(h)": _DEG / _SQRT_H,
                "rad/sqrt(s)": 1.0,
            },
        ),
        "bias_instability": ("rad/s", {"rad/s": 1.0, "deg/s": _DEG, "deg/h": _DEG / 3600.0}),
        "random_walk": (
            "rad/s^2/sqrt(Hz)",
            {
                "rad/s^2/sqrt(hz)": 1.0,
                "deg/s^2/sqrt(hz)": _DEG,
                "deg/h/sqrt(h)": _DEG / 3600.0 / _SQRT_H,
                "deg/s/sqrt(s)": _DEG,
            },
        ),
        "rate_ramp": ("rad/s^2", {"rad/s^2": 1.0, "deg/s^2": _DEG, "deg/h^2": _DEG / 3600.0**2}),
    },
    "acc": {
        "quantization": ("m/s", {"m/s": 1.0}),
        "white": (
            "m/s^2/sqrt(Hz)",
            {
                "m/s^2/sqrt(hz)": 1.0,
                "ug/sqrt(hz)": 1e-6 * _G,
                "mg/sqrt(hz)": 1e-3 * _G,
                "g/sqrt(hz)": _G,
                "m/s/sqrt(h)": 1.0 / _SQRT_H,
                "m/s/sqrt(s)": 1.0,
            },
        ),
        "bias_instability": ("m/s^2", {"m/s^2": 1.0, "mg": 1e-3 * _G, "ug": 1e-6 * _G, "g": _G}),
        "random_walk": (
            "m/s^3/sqrt(Hz)",
            {"m/s^3/sqrt(hz)": 1.0, "ug/s/sqrt(hz)": 1e-6 * _G, "mg/s/sqrt(hz)": 1e-3 * _G},
        ),
        "rate_ramp": ("m/s^3", {"m/s^3": 1.0, "mg/s": 1e-3 * _G}),
    },
}
UNITS["mag"] = {
    "white": ("uT/sqrt(Hz)", {"ut/sqrt(hz)": 1.0, "nt/sqrt(hz)": 1e-3, "mgauss/sqrt(hz)": 0.1}),
    "bias_instability": ("uT", {"ut": 1.0, "nt": 1e-3, "mgauss": 0.1, "gauss": 100.0}),
}


@dataclass(frozen=True)
class Limit:
    """One datasheet limit, converted to SI.

    Attributes:
        sensor: "acc", "gyr" or "mag".
        term: IEEE term name (``white``, ``bias_instability``, ...).
        max_si: the largest accepted value in ``si_unit``.
        si_unit: the unit imulab reports the term in.
        value, unit: the limit as the user wrote it (for messages and reports).
    """

    sensor: str
    term: str
    max_si: float
    si_unit: str
    value: float
    unit: str

    def verdict(self, fitted: float | None) -> bool | None:
        """True when ``fitted`` (SI) is within the limit, False above it, None when unknown."""
        if fitted is None or not math.isfinite(fitted):
            return None
        return fitted <= self.max_si


def _unit_key(unit: str) -> str:
    return unit.strip().lower().replace(" ", "").replace("√", "sqrt").replace("µ", "u")


def _limit(sensor: str, term: str, entry: Any) -> Limit:
    where = f"spec: {sensor}.{term}"
    if not isinstance(entry, Mapping) or "max" not in entry or "unit" not in entry:
        raise InputError(f"{where}: expected {{max: NUMBER, unit: UNIT}}, got {entry!r}")
    si_unit, factors = UNITS[sensor][term]
    unit = str(entry["unit"])
    factor = factors.get(_unit_key(unit))
    if factor is None:
        known = ", ".join(sorted({si_unit.lower(), *factors}))
        raise InputError(f"{where}: unknown unit {unit!r}; known: {known}")
    try:
        value = float(entry["max"])
    except (TypeError, ValueError):
        raise InputError(f"{where}: max must be a number, got {entry['max']!r}") from None
    if not math.isfinite(value) or value <= 0:
        raise InputError(f"{where}: max must be a positive number, got {value!r}")
    return Limit(sensor, term, value * factor, si_unit, value, unit)


def parse_spec(spec: Mapping[str, Any]) -> tuple[Limit, ...]:
    """The limits of a spec mapping (see the module docstring); InputError names a bad entry."""
    if not isinstance(spec, Mapping):
        raise InputError("spec: expected a mapping of sensor -> term -> {max, unit}")
    limits = []
    for sensor, terms in spec.items():
        if sensor not in UNITS:
            raise InputError(f"spec: unknown sensor {sensor!r}; expected one of acc, gyr, mag")
        if not isinstance(terms, Mapping):
            raise InputError(f"spec: {sensor}: expected a mapping of term -> {{max, unit}}")
        for term, entry in terms.items():
            if term not in UNITS[sensor]:
                known = ", ".join(UNITS[sensor])
                raise InputError(f"spec: {sensor}: unknown term {term!r}; known: {known}")
            limits.append(_limit(sensor, term, entry))
    return tuple(limits)


def load_spec(path: str | Path) -> tuple[Limit, ...]:
    """Read and parse a YAML spec file (InputError for a missing or malformed file)."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise InputError(f"spec: cannot read {path}: {exc.strerror}") from None
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise InputError(f"spec: {path} is not valid YAML: {str(exc).splitlines()[0]}") from None
    return parse_spec(data or {})
