"""ViserHub: stopping a view never waits for one still being built.

A delete (or a data change) of a dataset whose 3D view was starting used to wait for the view's
build (up to 30 s) before answering; the view is now stopped as soon as its builder finishes.
"""

from __future__ import annotations

import threading

import numpy as np

from imulab.viz.server import AttitudeView, ViserHub


def _attitude(_: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    t = np.linspace(0.0, 1.0, 11)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (t.size, 1))
    return {"reference": (t, q)}


def test_invalidate_does_not_wait_for_a_view_being_built() -> None:
    release = threading.Event()
    entered = threading.Event()

    def slow_attitude(dataset_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        entered.set()
        release.wait(timeout=60.0)  # the build is held here until the test lets it go
        return _attitude(dataset_id)

    hub = ViserHub(slow_attitude)
    built: list[AttitudeView] = []
    builder = threading.Thread(target=lambda: built.append(hub.view("d")), daemon=True)
    builder.start()
    assert entered.wait(timeout=30.0)

    stopper = threading.Thread(target=hub.invalidate, args=("d",), daemon=True)
    stopper.start()
    stopper.join(timeout=30.0)
    assert not stopper.is_alive(), "invalidate waited for the view being built"
    assert not built  # the build is still held

    release.set()
    builder.join(timeout=60.0)
    assert built and built[0]._stopped.is_set()  # stopped once built, not left running
    hub.close()


def test_invalidate_stops_a_built_view_at_once() -> None:
    hub = ViserHub(_attitude)
    view = hub.view("d")
    assert not view._stopped.is_set()
    hub.invalidate("d")
    assert view._stopped.is_set()
    assert hub.view("d") is not view  # a fresh view for the next page
    hub.close()
