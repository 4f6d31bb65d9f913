"""The estimator registry: every estimator declares itself once; a missing package is typed."""

from __future__ import annotations

import builtins
import importlib.util

import numpy as np
import pytest

from imulab.core import estimators
from imulab.core.attitude import ESTIMATORS, estimate_attitude
from imulab.core.estimators import Estimator, Option, Registry
from imulab.core.log import ImuLog
from imulab.errors import InputError, MissingDependency


def _static_log(n: int = 400, fs: float = 100.0) -> ImuLog:
    rng = np.random.default_rng(2)
    return ImuLog(
        t=np.arange(n) / fs,
        acc=np.array([0.0, 0.0, 9.81]) + 0.01 * rng.standard_normal((n, 3)),
        gyr=0.001 * rng.standard_normal((n, 3)),
        mag=np.array([0.0, 20.0, -40.0]) + 0.1 * rng.standard_normal((n, 3)),
        q_ref=None,
        rate=fs,
    )


def test_every_entry_declares_what_the_callers_need() -> None:
    assert ESTIMATORS == estimators.names()
    assert estimators.DEFAULT_ESTIMATOR in ESTIMATORS
    for entry in estimators.estimators():
        assert entry.label and entry.description
        assert set(entry.axes) <= {6, 9} and 6 in entry.axes
        assert all(isinstance(o, Option) and o.description for o in entry.options)


def test_a_new_estimator_is_one_registry_entry() -> None:
    def still(log, mag, options):
        q = np.zeros((log.n, 4))
        q[:, 0] = 1.0
        return q, None, {"k": options.get("k", 1.0)}

    reg = Registry(estimators.estimators())
    reg.register(
        Estimator("still", "still", "identity", (Option("k", 1.0, "", "k"),), (6,), True, still)
    )
    assert reg.names()[-1] == "still"
    with pytest.raises(ValueError, match="twice"):
        reg.register(reg.get("still"))
    with pytest.raises(InputError, match="unknown estimator 'nope'"):
        reg.get("nope")
    with pytest.raises(InputError, match="unknown option"):
        reg.get("still").check_options({"gain": 2})


@pytest.mark.parametrize("name,module", [("vqf", "vqf"), ("madgwick", "ahrs.filters")])
def test_missing_optional_package_is_a_typed_error(monkeypatch, name, module) -> None:
    real_import = builtins.__import__

    def no_package(mod, *args, **kwargs):
        if mod == module or mod.startswith(module.split(".")[0] + "."):
            raise ImportError(f"No module named {mod!r}")
        return real_import(mod, *args, **kwargs)

    monkeypatch.setattr(builtins, "__import__", no_package)
    with pytest.raises(MissingDependency) as info:
        estimate_attitude(_static_log(), name)
    assert info.value.package in ("vqf", "ahrs") and info.value.extra == "bench"
    assert isinstance(info.value, InputError)  # the API and the CLI still answer 400 / exit 2


@pytest.mark.skipif(importlib.util.find_spec("vqf") is None, reason="vqf (bench extra) missing")
def test_registered_vqf_is_available_and_runs() -> None:
    assert estimators.get("vqf").available()
    res = estimate_attitude(_static_log(), "vqf")
    assert res.q.shape == (400, 4) and res.params["variant"] == "online"
