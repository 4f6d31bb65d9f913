"""The 3D view's attitude tracks, computed once per dataset (and run) as a job, then cached.

Without a finished run, showing a dataset in 3D means estimating its attitude from the raw
signals (about 1 CPU-second per million samples). Done in the request's thread pool on every
page load, any client could keep the CPU busy outside the job limit; here the computation is a
``JobManager`` job (kind ``attitude3d``, within ``max_concurrent_jobs``), concurrent requests
for the same dataset wait for the same job, and the result is kept per (dataset, newest finished
run) in a small LRU, so a page load after the first costs one catalog query.
"""

from __future__ import annotations

import threading
from collections import OrderedDict
from collections.abc import Callable
from concurrent.futures import Future

import numpy as np

from imulab.core.attitude import estimate_attitude
from imulab.core.estimators import DEFAULT_ESTIMATOR
from imulab.errors import InputError
from imulab.service.channels import attitude_quaternion_columns
from imulab.service.jobs import JobContext, JobManager
from imulab.service.store import Store

Tracks = dict[str, tuple[np.ndarray, np.ndarray]]
Compute = Callable[[Store, str], Tracks]
_Key = tuple[str, str | None]

WAIT_S = 600.0
"""Longest a request waits for its dataset's tracks job, s."""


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


class TrackCache:
    """``get(dataset_id)`` -> tracks, computed by ``compute(store, dataset_id)`` in a job.

    Parameters
    ----------
    store, jobs:
        The service's store and job manager.
    compute:
        ``compute(store, dataset_id) -> {name: (t (n,) s, q (n, 4) wxyz)}``.
    keep:
        How many datasets' tracks stay cached (least recently used dropped).
    """

    def __init__(self, store: Store, jobs: JobManager, compute: Compute, keep: int = 8) -> None:
        self._store = store
        self._jobs = jobs
        self._compute = compute
        self._keep = keep
        self._lock = threading.Lock()
        self._done: OrderedDict[_Key, Tracks] = OrderedDict()
        self._pending: dict[_Key, Future[Tracks]] = {}
        self.computed = 0  # how many jobs ran (for tests and logs)

    def _key(self, dataset_id: str) -> _Key:
        """The dataset and its newest finished run (404 for an unknown dataset)."""
        done = [r["id"] for r in self._store.runs(dataset_id) if r["status"] == "done"]
        return dataset_id, (done[0] if done else None)

    def get(self, dataset_id: str) -> Tracks:
        """The tracks of ``dataset_id``; blocking (call from a worker thread, never the loop)."""
        key = self._key(dataset_id)
        with self._lock:
            hit = self._done.get(key)
            if hit is not None:
                self._done.move_to_end(key)
                return hit
            future = self._pending.get(key)
            owner = future is None
            if future is None:
                future = Future()
                self._pending[key] = future
        if owner:
            self._submit(key, future)
        return future.result(timeout=WAIT_S)

    def _submit(self, key: _Key, future: Future[Tracks]) -> None:
        dataset_id = key[0]

        def job(ctx: JobContext) -> None:
            ctx.progress(0.0, "estimating the attitude for the 3D view")
            try:
                tracks = self._compute(self._store, dataset_id)
            except BaseException as exc:
                self._finish(key, future, exc=exc)
                raise
            self._finish(key, future, tracks=tracks)

        def cancelled() -> None:
            self._finish(key, future, exc=InputError("the 3D view's job was cancelled", 503))

        self._jobs.submit("attitude3d", job, dataset_id=dataset_id, on_cancel=cancelled)

    def _finish(
        self,
        key: _Key,
        future: Future[Tracks],
        tracks: Tracks | None = None,
        exc: BaseException | None = None,
    ) -> None:
        with self._lock:
            if self._pending.get(key) is future:
                del self._pending[key]
            if tracks is not None:
                self.computed += 1
                self._done[key] = tracks
                while len(self._done) > self._keep:
                    self._done.popitem(last=False)
        if future.done():
            return
        if exc is not None:
            future.set_exception(exc)
        else:
            future.set_result(tracks if tracks is not None else {})

    def invalidate(self, dataset_id: str) -> None:
        """Forget the tracks of ``dataset_id`` (it was deleted)."""
        with self._lock:
            for key in [k for k in self._done if k[0] == dataset_id]:
                del self._done[key]
