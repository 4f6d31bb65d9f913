"""The attitude estimators, one module each, gathered in one registry.

To add an estimator: write a module here that declares ``ESTIMATORS`` (its
:class:`~imulab.core.estimators.registry.Estimator` entries: name, label, options with units and
defaults, 6/9 axis, online/offline, run) and add it to ``_MODULES`` below. ``estimate_attitude``,
the CLI, ``GET /api/v1/meta`` and the page then offer it with no other edit.
"""

from __future__ import annotations

from imulab.core.estimators import imulab_ahrs, madgwick, thesis_ekf, vqf
from imulab.core.estimators.registry import Estimator, Option, Registry, RunFn

_MODULES = (imulab_ahrs, thesis_ekf, vqf, madgwick)

REGISTRY = Registry(entry for module in _MODULES for entry in module.ESTIMATORS)

DEFAULT_ESTIMATOR = "imulab"
"""The one default: ``estimate_attitude``, ``imulab attitude``, the API and the page."""


def get(name: str) -> Estimator:
    """The estimator called ``name`` (InputError listing the choices otherwise)."""
    return REGISTRY.get(name)


def estimators() -> tuple[Estimator, ...]:
    """Every registered estimator, in menu order."""
    return REGISTRY.all()


def names() -> tuple[str, ...]:
    """The names of every registered estimator, in menu order."""
    return REGISTRY.names()


__all__ = [
    "DEFAULT_ESTIMATOR",
    "REGISTRY",
    "Estimator",
    "Option",
    "Registry",
    "RunFn",
    "estimators",
    "get",
    "names",
]
