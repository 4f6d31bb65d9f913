"""The estimator registry: what an attitude estimator declares, and the lookup by name.

Every estimator module (``imulab.core.estimators.*``) declares its :class:`Estimator` entries;
``estimate_attitude``, the CLI's ``--estimator`` choices, ``GET /api/v1/meta`` and the page's
estimator menu all read them from here, so adding an estimator touches no caller.
"""

from __future__ import annotations

import importlib.util
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from imulab.core.log import ImuLog
from imulab.errors import InputError

#: ``run(log, mag, options) -> (q (n, 4) wxyz sensor -> ENU, gyro bias (n, 3) rad/s or None,
#: the parameters that ran)``; ``mag`` is the (n, 3) magnetometer for 9-axis, else None.
RunFn = Callable[[ImuLog, np.ndarray | None, Mapping[str, Any]], tuple[Any, Any, dict[str, Any]]]


@dataclass(frozen=True)
class Option:
    """One option of an estimator: its name, default, unit ("" when it has none) and meaning."""

    name: str
    default: Any
    unit: str
    description: str

    def to_json(self) -> dict[str, Any]:
        default = self.default if isinstance(self.default, (int, float, str, bool)) else None
        return {
            "name": self.name,
            "default": default,
            "unit": self.unit,
            "description": self.description,
        }


@dataclass(frozen=True)
class Estimator:
    """An attitude estimator as the registry holds it.

    Attributes:
        name: the value callers pass (``--estimator``, the API's ``estimator``).
        label: a short name for a menu.
        description: one sentence on what it is.
        options: the keyword options ``estimate_attitude`` passes on, with units and defaults.
        axes: (6,) or (6, 9): 6-axis (acc + gyr) and, with 9, magnetometer heading.
        online: True for a causal (real-time) estimator, False for forward-backward.
        run: the callable (:data:`RunFn`).
        requires: the optional Python package it imports (None: always available).
        open_options: options are passed through unchecked (the package's own names).
    """

    name: str
    label: str
    description: str
    options: tuple[Option, ...]
    axes: tuple[int, ...]
    online: bool
    run: RunFn
    requires: str | None = None
    open_options: bool = False

    def available(self) -> bool:
        """True when its optional package (if any) can be imported."""
        return self.requires is None or importlib.util.find_spec(self.requires) is not None

    def check_options(self, options: Mapping[str, Any]) -> None:
        """InputError naming any option this estimator does not take."""
        if self.open_options:
            return
        known = [o.name for o in self.options]
        unknown = set(options) - set(known)
        if unknown:
            raise InputError(
                f"{self.name}: unknown option(s) {sorted(unknown)}; expected {sorted(known)}"
            )

    def to_json(self) -> dict[str, Any]:
        """The entry as ``GET /api/v1/meta`` serves it."""
        return {
            "name": self.name,
            "label": self.label,
            "description": self.description,
            "options": [o.to_json() for o in self.options],
            "axes": list(self.axes),
            "online": self.online,
            "requires": self.requires,
            "available": self.available(),
        }


class Registry:
    """Estimators by name, in the order they were given (the menu order)."""

    def __init__(self, entries: Iterable[Estimator] = ()) -> None:
        self._by_name: dict[str, Estimator] = {}
        for entry in entries:
            self.register(entry)

    def register(self, entry: Estimator) -> Estimator:
        """Add ``entry``; ValueError when its name is taken (a programming error)."""
        if entry.name in self._by_name:
            raise ValueError(f"estimator {entry.name!r} is registered twice")
        self._by_name[entry.name] = entry
        return entry

    def get(self, name: str) -> Estimator:
        """The estimator called ``name``; InputError listing the choices otherwise."""
        entry = self._by_name.get(name)
        if entry is None:
            raise InputError(f"unknown estimator {name!r}; choose from {', '.join(self.names())}")
        return entry

    def names(self) -> tuple[str, ...]:
        return tuple(self._by_name)

    def all(self) -> tuple[Estimator, ...]:
        return tuple(self._by_name.values())
