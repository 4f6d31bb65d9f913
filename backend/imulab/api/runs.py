"""/api/v1/runs and /api/v1/jobs: run results, CSV export, job progress (SSE) and cancel."""

from __future__ import annotations

import asyncio
import contextlib
import json
import os
from collections.abc import AsyncIterator
from typing import Annotated, Any

from fastapi import APIRouter, Query
from fastapi.responses import FileResponse, StreamingResponse
from starlette.background import BackgroundTask

from imulab.api.deps import Services, ServicesDep
from imulab.api.schemas import JobState
from imulab.errors import InputError
from imulab.io.export import write_csv
from imulab.service.export import export_log
from imulab.service.jobs import TERMINAL
from imulab.service.store import check_id, new_id

router = APIRouter(tags=["runs"])
SSE_KEEPALIVE = 15.0  # s between keep-alive comments on an idle event stream


@router.get("/runs/{run_id}", summary="Run parameters, status/progress, summary and verdict")
async def get_run(run_id: str, services: ServicesDep) -> dict[str, Any]:
    run = services.store.run(run_id)
    run.pop("file", None)
    if run["job_id"]:
        try:
            job = services.jobs.get(run["job_id"])
        except InputError:
            job = None
        run["job"] = job
        run["progress"] = job["progress"] if job else None
    else:
        run["job"] = None
        run["progress"] = 1.0 if run["status"] == "done" else None
    return run


@router.get(
    "/runs/{run_id}/export.csv",
    response_class=FileResponse,
    summary="Filtered samples and attitude as CSV, parameters in the header comment",
)
async def export_csv(
    run_id: str,
    services: ServicesDep,
    t0: Annotated[float | None, Query(description="start of the range, s")] = None,
    t1: Annotated[float | None, Query(description="end of the range, s")] = None,
) -> FileResponse:
    store = services.store
    run = store.run(run_id)
    if run["status"] != "done":
        raise InputError(f"run {run_id!r} is {run['status']}; export needs a finished run", 400)
    meta = store.dataset(run["dataset_id"])
    tmp = store.tmp_dir / f"export-{new_id()}.csv"

    def write() -> None:
        flog, extra, comments = export_log(store, run_id, t0, t1)
        write_csv(tmp, flog, comments=comments, extra=extra)

    try:
        await services.run(write)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in meta["name"])[:60]
    suffix = "" if t0 is None and t1 is None else "-range"
    return FileResponse(
        tmp,
        media_type="text/csv",
        filename=f"{stem}-filtered-{run_id[:8]}{suffix}.csv",
        background=BackgroundTask(os.unlink, tmp),
    )


@router.get("/jobs/{job_id}", response_model=JobState, summary="State of a job")
async def get_job(job_id: str, services: ServicesDep) -> dict[str, Any]:
    return services.jobs.get(job_id)


@router.delete("/jobs/{job_id}", response_model=JobState, summary="Cancel a job")
async def cancel_job(job_id: str, services: ServicesDep) -> dict[str, Any]:
    return services.jobs.cancel(job_id)


@router.get(
    "/jobs/{job_id}/events",
    response_class=StreamingResponse,
    summary="Server-sent events: the job's state on every change until it ends",
)
async def job_events(job_id: str, services: ServicesDep) -> StreamingResponse:
    check_id(job_id, "job")
    services.jobs.get(job_id)
    services.streams.check()
    return StreamingResponse(
        _job_events(services, job_id),
        media_type="text/event-stream",
        headers={"Cache-Control": "no-store", "X-Accel-Buffering": "no"},
    )


async def _job_events(services: Services, job_id: str) -> AsyncIterator[str]:
    """The job's state on every change (woken by the job manager, no polling), a keep-alive
    comment every ``SSE_KEEPALIVE`` s, until the job ends."""
    loop = asyncio.get_running_loop()
    changed = asyncio.Event()

    def notify() -> None:
        with contextlib.suppress(RuntimeError):  # the loop is closed: the stream is gone
            loop.call_soon_threadsafe(changed.set)

    unwatch = services.jobs.watch(job_id, notify)
    services.streams.opened()
    try:
        last: tuple[Any, ...] | None = None
        while True:
            changed.clear()
            state = services.jobs.get(job_id)
            key = (state["status"], state["progress"], state["message"])
            if key != last:
                last = key
                yield f"event: {'end' if state['status'] in TERMINAL else 'progress'}\n"
                yield f"data: {json.dumps(state)}\n\n"
                if state["status"] in TERMINAL:
                    return
            try:
                await asyncio.wait_for(changed.wait(), SSE_KEEPALIVE)
            except asyncio.TimeoutError:
                yield ": keep-alive\n\n"
    finally:
        unwatch()
        services.streams.closed()
