"""Background jobs: CPU work in a thread pool with progress, cancellation and a catalog record.

A job is a function ``fn(ctx)`` run on a worker thread; it reports through ``ctx.progress(f, msg)``
(f in [0, 1]) and checks ``ctx.check_cancelled()`` between steps, which raises
:class:`JobCancelled` once ``cancel(job_id)`` was called. State changes are written to the
catalog's ``jobs`` table, so ``GET /jobs/{id}`` works across restarts (interrupted jobs are marked
failed by the store at startup), and every change bumps a version number that the SSE endpoint
waits on.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from imulab.errors import InputError
from imulab.service.store import Store, new_id

log = logging.getLogger("imulab.jobs")

TERMINAL = ("done", "failed", "cancelled")
MAX_ERROR_CHARS = 1000
"""Longest error message a job keeps (the catalog and every GET /jobs carry it)."""


class JobCancelled(Exception):
    """Raised inside a job once it has been asked to stop."""


@dataclass
class JobContext:
    """What a running job sees: progress reporting and the cancellation flag."""

    job_id: str
    _manager: JobManager
    _cancel: threading.Event = field(default_factory=threading.Event)

    def progress(self, fraction: float, message: str) -> None:
        """Report ``fraction`` (0..1) done with a short ``message``; raises if cancelled."""
        self.check_cancelled()
        self._manager._set(self.job_id, progress=min(max(fraction, 0.0), 1.0), message=message)

    def check_cancelled(self) -> None:
        if self._cancel.is_set():
            raise JobCancelled(self.job_id)

    @property
    def cancelled(self) -> bool:
        return self._cancel.is_set()


class JobManager:
    """Runs jobs on ``workers`` threads and keeps their live state (catalog-backed)."""

    def __init__(self, store: Store, workers: int) -> None:
        self._store = store
        self._pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="imulab-job")
        self._lock = threading.Lock()
        self._changed = threading.Condition(self._lock)
        self._live: dict[str, dict[str, Any]] = {}
        self._contexts: dict[str, JobContext] = {}
        self._futures: dict[str, Future[None]] = {}
        self._on_cancel: dict[str, Callable[[], None]] = {}
        self._watchers: dict[str, list[Callable[[], None]]] = {}
        self._version = 0

    def shutdown(self) -> None:
        """Cancel what is running and stop the workers (called from the app's lifespan)."""
        with self._lock:
            contexts = list(self._contexts.values())
        for ctx in contexts:
            ctx._cancel.set()
        self._pool.shutdown(wait=True, cancel_futures=True)

    def submit(
        self,
        kind: str,
        fn: Callable[[JobContext], None],
        dataset_id: str | None = None,
        run_id: str | None = None,
        job_id: str | None = None,
        on_cancel: Callable[[], None] | None = None,
        on_error: Callable[[str], None] | None = None,
    ) -> str:
        """Queue ``fn`` and return its job id; ``on_cancel``/``on_error`` clean up after it."""
        job_id = job_id or new_id()
        self._store.add_job(job_id, kind, dataset_id, run_id)
        ctx = JobContext(job_id, self)
        with self._lock:
            self._live[job_id] = {
                "id": job_id,
                "kind": kind,
                "dataset_id": dataset_id,
                "run_id": run_id,
                "status": "queued",
                "progress": 0.0,
                "message": "queued",
                "error": None,
                "created": time.time(),
            }
            self._contexts[job_id] = ctx
            if on_cancel is not None:
                self._on_cancel[job_id] = on_cancel
        self._futures[job_id] = self._pool.submit(self._run, ctx, fn, on_cancel, on_error)
        return job_id

    def _run(
        self,
        ctx: JobContext,
        fn: Callable[[JobContext], None],
        on_cancel: Callable[[], None] | None,
        on_error: Callable[[str], None] | None,
    ) -> None:
        job_id = ctx.job_id
        try:
            ctx.check_cancelled()
            self._set(job_id, status="running", message="running", persist=True)
            fn(ctx)
        except JobCancelled:
            if on_cancel:
                on_cancel()
            self._set(job_id, status="cancelled", message="cancelled", persist=True)
        except InputError as exc:
            msg = str(exc)[:MAX_ERROR_CHARS]
            if on_error:
                on_error(msg)
            self._set(job_id, status="failed", message="failed", error=msg, persist=True)
        except Exception as exc:  # a bug, not the user's fault: keep the server alive, say so
            log.exception("job %s failed", job_id)
            msg = f"internal error: {type(exc).__name__}: {exc}"[:MAX_ERROR_CHARS]
            if on_error:
                on_error(msg)
            self._set(job_id, status="failed", message="failed", error=msg, persist=True)
        else:
            self._set(job_id, status="done", progress=1.0, message="done", persist=True)
        finally:
            with self._lock:
                self._contexts.pop(job_id, None)
                self._on_cancel.pop(job_id, None)
            self._futures.pop(job_id, None)

    def _set(self, job_id: str, persist: bool = False, **changes: Any) -> None:
        with self._lock:
            state = self._live.get(job_id)
            if state is None:
                return
            state.update(changes)
            self._version += 1
            self._changed.notify_all()
            watchers = list(self._watchers.get(job_id, ()))
        for notify in watchers:
            notify()
        if persist or "progress" in changes:
            self._store.update_job(
                job_id,
                status=changes.get("status"),
                progress=changes.get("progress"),
                message=changes.get("message"),
                error=changes.get("error"),
            )

    def watch(self, job_id: str, notify: Callable[[], None]) -> Callable[[], None]:
        """Call ``notify()`` (from the thread that changed it) on every change of the job's state;
        returns the function that stops it. Lets an event stream sleep until something happens
        instead of polling."""
        with self._lock:
            self._watchers.setdefault(job_id, []).append(notify)

        def unwatch() -> None:
            with self._lock:
                watchers = self._watchers.get(job_id, [])
                if notify in watchers:
                    watchers.remove(notify)
                if not watchers:
                    self._watchers.pop(job_id, None)

        return unwatch

    def cancel(self, job_id: str) -> dict[str, Any]:
        """Ask a job to stop; returns its state. Finished jobs are left as they are."""
        state = self.get(job_id)
        if state["status"] in TERMINAL:
            return state
        with self._lock:
            ctx = self._contexts.get(job_id)
        if ctx is not None:
            ctx._cancel.set()
        future = self._futures.get(job_id)
        if future is not None and future.cancel():  # never started: finish it here
            with self._lock:
                self._contexts.pop(job_id, None)
                cleanup = self._on_cancel.pop(job_id, None)
            self._futures.pop(job_id, None)
            if cleanup is not None:
                cleanup()
            self._set(job_id, status="cancelled", message="cancelled", persist=True)
        return self.get(job_id)

    def get(self, job_id: str) -> dict[str, Any]:
        """The job's live state, or its catalog record when it ran in an earlier process."""
        with self._lock:
            state = self._live.get(job_id)
            if state is not None:
                return dict(state)
        row = self._store.job(job_id)
        return {
            k: row[k]
            for k in (
                "id",
                "kind",
                "dataset_id",
                "run_id",
                "status",
                "progress",
                "message",
                "error",
                "created",
            )
        }

    def wait_change(self, version: int, timeout: float) -> int:
        """Block until the state version moves past ``version`` (or ``timeout`` s); new version."""
        with self._lock:
            if self._version == version:
                self._changed.wait(timeout)
            return self._version

    @property
    def version(self) -> int:
        with self._lock:
            return self._version

    def wait(self, job_id: str, timeout: float = 60.0) -> dict[str, Any]:
        """Block until the job is terminal (used by tests and the CLI-free benchmark)."""
        deadline = time.monotonic() + timeout
        version = self.version
        while True:
            state = self.get(job_id)
            if state["status"] in TERMINAL:
                return state
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise TimeoutError(f"job {job_id} still {state['status']} after {timeout} s")
            version = self.wait_change(version, min(remaining, 0.5))
