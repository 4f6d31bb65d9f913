"""Orientation tracks for the 3D view: the reference and the newest run's estimates."""

from __future__ import annotations

import numpy as np

from imulab.core.attitude import estimate_attitude
from imulab.core.estimators import DEFAULT_ESTIMATOR
from imulab.errors import InputError
from imulab.service.channels import attitude_quaternion_columns
from imulab.service.store import Store


def attitude_tracks(store: Store, dataset_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Orientation tracks for the 3D view: {name: (t (n,) s, q (n, 4) wxyz sensor -> ENU)}.

    The reference (when the log has one) and, from the newest finished run, the estimates from
    raw and filtered signals; with no finished run yet, the raw estimate of the default
    estimator is computed here. Raises InputError 404 for an unknown dataset.
    """
    data = store.arrays(dataset_id)
    log = data.log
    tracks: dict[str, tuple[np.ndarray, np.ndarray]] = {}
    if log.q_ref is not None:
        tracks["reference"] = (log.t, log.q_ref)
    done = [r for r in store.runs(dataset_id) if r["status"] == "done"]
    if done:
        cols = store.run_columns(done[0]["id"]).columns
        for label in ("raw", "filtered"):
            names = attitude_quaternion_columns(label)
            if all(n in cols for n in names):
                q = np.ascontiguousarray(np.column_stack([cols[n] for n in names]))
                tracks[label] = (log.t, q)
    if "raw" not in tracks and log.acc is not None and log.gyr is not None:
        tracks["raw"] = (log.t, np.asarray(estimate_attitude(log, estimator=DEFAULT_ESTIMATOR).q))
    if not tracks:
        raise InputError(f"dataset {dataset_id!r} has no orientation to show (no acc + gyr)", 404)
    return tracks
