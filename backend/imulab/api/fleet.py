"""/api/v1/fleet: a batch over stored datasets as a job, its results, and a results file opened.

``POST /fleet`` with dataset ids and an optional spec starts a job (progress over
``/jobs/{id}/events``); ``GET /fleet/{job_id}`` answers its table once done; ``POST
/fleet/results`` reads a Parquet file written by ``imulab batch -o`` (raw body or multipart).
"""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Body, Query, Request, Response
from pydantic import BaseModel, Field

from imulab.api.deps import ServicesDep
from imulab.api.report import parse_spec_query
from imulab.api.upload import receive_to_file
from imulab.errors import InputError
from imulab.service import fleet
from imulab.service.jobs import JobContext
from imulab.service.store import check_id, new_id

router = APIRouter(tags=["fleet"])


class FleetRequest(BaseModel):
    dataset_ids: list[Annotated[str, Field(max_length=64)]] = Field(
        min_length=1, max_length=fleet.MAX_DATASETS, description="stored datasets to characterize"
    )
    spec: dict[str, dict[str, dict[str, Any]]] | None = Field(
        None, description="datasheet limits, the format of imulab batch --spec"
    )


class FleetJob(BaseModel):
    job_id: str
    status: str


class FleetLimit(BaseModel):
    sensor: str
    term: str
    value: float
    unit: str
    max_si: float
    si_unit: str


class FleetResults(BaseModel):
    rows: list[dict[str, Any]] = Field(description="one per log x sensor x axis (SI units)")
    limits: list[FleetLimit]
    terms: list[str]
    units: int = Field(description="distinct logs")
    failed: int = Field(description="logs that failed")


def _paths(services: Any, job_id: str) -> tuple[Any, Any]:
    base = services.store.data_dir / "fleet"
    return base / f"{job_id}.parquet", base / f"{job_id}.spec.json"


@router.post(
    "/fleet", response_model=FleetJob, status_code=202, summary="Characterize stored datasets"
)
async def start_fleet(services: ServicesDep, body: Annotated[FleetRequest, Body()]) -> FleetJob:
    for dataset_id in body.dataset_ids:
        check_id(dataset_id, "dataset")
        services.store.dataset(dataset_id)
    limits = fleet.limits_of(body.spec)  # a bad spec is refused now, not in the job
    job_id = new_id()
    out, spec_file = _paths(services, job_id)
    out.parent.mkdir(parents=True, exist_ok=True)
    spec_file.write_text(json.dumps(body.spec or {}), encoding="utf-8")
    ids = list(dict.fromkeys(body.dataset_ids))

    def job(ctx: JobContext) -> None:
        fleet.run_fleet(services.store, ids, limits, out, ctx.progress)

    services.jobs.submit("fleet", job, job_id=job_id)
    return FleetJob(job_id=job_id, status="queued")


@router.get("/fleet/{job_id}", response_model=FleetResults, summary="A fleet job's results")
async def get_fleet(job_id: str, services: ServicesDep) -> dict[str, Any]:
    check_id(job_id, "job")
    state = services.jobs.get(job_id)
    if state["kind"] != "fleet":
        raise InputError(f"job {job_id!r} is not a fleet job", 404)
    if state["status"] != "done":
        raise InputError(f"fleet job {job_id!r} is {state['status']}, not done", 409)
    out, spec_file = _paths(services, job_id)
    limits = fleet.limits_of(json.loads(spec_file.read_text(encoding="utf-8")))
    frame = await services.run(fleet.read_results, out)
    return fleet.frame_json(frame, limits)


@router.post(
    "/fleet/results",
    response_model=FleetResults,
    summary="Open a results file of imulab batch (Parquet, raw body or multipart 'file')",
)
async def open_results(
    request: Request,
    services: ServicesDep,
    response: Response,
    spec: Annotated[str | None, Query(description="datasheet limits as JSON")] = None,
) -> dict[str, Any]:
    limits = fleet.limits_of(parse_spec_query(spec))
    tmp = services.store.tmp_dir / f"fleet-{new_id()}.parquet"
    try:
        await receive_to_file(request, tmp, services.settings.max_upload_bytes)
        frame = await services.run(fleet.read_results, tmp)
    finally:
        tmp.unlink(missing_ok=True)
    response.headers["Cache-Control"] = "no-store"
    return fleet.frame_json(frame, limits)
