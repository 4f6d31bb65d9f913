"""/api/v1/datasets and /api/v1/uploads: upload, preview and confirm, list, metadata, analyses."""

from __future__ import annotations

import asyncio
import json
import logging
import time
from pathlib import Path
from typing import Annotated, Any

from fastapi import APIRouter, Body, Query, Request, Response
from fastapi.responses import JSONResponse, PlainTextResponse

from imulab.api.deps import Services, ServicesDep
from imulab.api.schemas import ConfirmRequest, FilterRequest, PreviewRequest, RunCreated
from imulab.api.upload import clean_filename, receive_to_file, sniff_columns
from imulab.core.log import ImuLog
from imulab.errors import InputError
from imulab.service import analysis
from imulab.service.store import channel_names, check_id

router = APIRouter(tags=["datasets"])
logger = logging.getLogger("imulab.api")

UNIT_CHOICES = {
    "t": ["s", "ms", "us", "ns"],
    "acc": ["m/s^2", "g", "mg"],
    "gyr": ["rad/s", "deg/s", "mdeg/s", "mrad/s"],
    "mag": ["uT", "nT", "mT", "T", "gauss", "mgauss"],
}


def _parse_mapping(text: str | None) -> dict[str, str] | None:
    if text is None or not text.strip():
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"mapping is not valid JSON: {exc.msg} at character {exc.pos}") from None
    if not isinstance(value, dict) or not all(
        isinstance(k, str) and (v is None or isinstance(v, (str, int, float, dict, list)))
        for k, v in value.items()
    ):
        raise InputError(
            'mapping must be a JSON object, e.g. {"acc_x": "AccX", "units": {"acc": "g"}}'
        )
    return value


def _load(services: Services, path: Path, filename: str, mapping: dict[str, str] | None) -> ImuLog:
    from imulab.io.loader import load

    limit = services.settings.max_samples
    try:
        log = load(path, mapping=mapping, filename=filename, max_rows=limit)
    except InputError:
        raise
    except Exception as exc:  # whatever a user's bytes trip in the reader is a 400, not a 500
        logger.warning("loader failed on %s", filename, exc_info=True)
        raise InputError(f"{filename}: cannot be read as a CSV log ({exc})") from None
    if log.n > limit:
        raise InputError(f"log has {log.n} samples, more than the limit of {limit}", 413)
    return log


PARSED_KEEP = 2
"""Logs parsed by a dry run kept in memory, so confirming the detected mapping is instant."""


def _mapping_key(mapping: dict[str, Any] | None) -> str:
    return json.dumps(mapping or {}, sort_keys=True)


def _remember_parsed(
    services: Services, upload_id: str, mapping: dict[str, Any] | None, log: ImuLog
) -> None:
    """Keep a dry run's parsed log, and start its Allan analysis at once: most previews are
    confirmed as they are, and the Allan plot is then ready when the page asks for it."""
    loop = asyncio.get_running_loop()
    allan = loop.run_in_executor(services.pool, _timed_allan, log)
    allan.add_done_callback(lambda f: f.exception())  # never "exception was never retrieved"
    cache = services.parsed
    cache[upload_id] = (_mapping_key(mapping), log, allan)
    while len(cache) > PARSED_KEEP:
        cache.pop(next(iter(cache)))


def _parsed(
    services: Services, upload_id: str, mapping: dict[str, Any] | None
) -> tuple[ImuLog, asyncio.Future[dict[str, Any]]] | None:
    hit = services.parsed.get(upload_id)
    if hit is None or hit[0] != _mapping_key(mapping):
        return None
    return hit[1], hit[2]


def _timed_allan(log: ImuLog) -> dict[str, Any]:
    started = time.perf_counter()
    result = analysis.allan_summary(log)
    result["seconds"] = round(time.perf_counter() - started, 3)
    return result


def _preview(log: ImuLog, path: Path) -> dict[str, Any]:
    return {
        "n": log.n,
        "rate": log.rate,
        "duration": log.duration,
        "channels": channel_names(log),
        "sensors": list(log.sensors()),
        "has_reference": log.q_ref is not None,
        "has_movement": log.movement is not None,
        "mapping": dict(log.mapping),
        "units": dict(log.units),
        "warnings": list(log.warnings),
        "columns": sniff_columns(path),
        "unit_choices": UNIT_CHOICES,
    }


@router.post(
    "/datasets",
    status_code=201,
    summary="Upload a log (multipart field 'file', or the raw body with ?filename=)",
    openapi_extra={
        "requestBody": {
            "content": {
                "multipart/form-data": {
                    "schema": {
                        "type": "object",
                        "properties": {
                            "file": {"type": "string", "format": "binary"},
                            "mapping": {"type": "string"},
                            "name": {"type": "string"},
                        },
                        "required": ["file"],
                    }
                },
                "application/octet-stream": {"schema": {"type": "string", "format": "binary"}},
            }
        }
    },
)
async def upload_dataset(
    request: Request,
    services: ServicesDep,
    response: Response,
    filename: Annotated[str | None, Query(max_length=200)] = None,
    dry_run: Annotated[bool, Query(description="detect and preview only; keep the upload")] = False,
    mapping: Annotated[str | None, Query(description="JSON channel -> column mapping")] = None,
    name: Annotated[str | None, Query(max_length=200)] = None,
) -> dict[str, Any]:
    """Stream the body to disk (413 past the limit), load it, then store it or keep it for review.

    With ``dry_run=1`` nothing is stored: the answer holds an ``upload_id`` and the detected
    mapping, units and warnings; POST /uploads/{upload_id}/confirm stores it (with a corrected
    mapping if needed). Otherwise the log is stored at once and its metadata returned.
    """
    store = services.store
    upload_id, part = store.new_upload_path()
    try:
        got = await receive_to_file(request, part, services.settings.max_upload_bytes)
        fname = (
            clean_filename(got.fields.get("filename") or got.filename or filename) or "upload.csv"
        )
        chosen = _parse_mapping(got.fields.get("mapping") or mapping)
        log = await services.run(_load, services, part, fname, chosen)
        preview = _preview(log, part)
        if dry_run:
            store.keep_upload(upload_id, part, fname)
            _remember_parsed(services, upload_id, chosen, log)
            response.status_code = 200
            return {"upload_id": upload_id, "filename": fname, "preview": preview}
        label = (got.fields.get("name") or name or fname)[:200]
        meta = await services.run(store.add_dataset, log, label, None, chosen is not None)
        return {"dataset": meta, "preview": preview}
    finally:
        part.unlink(missing_ok=True)


@router.get("/uploads/{upload_id}", summary="The preview of an upload waiting for confirmation")
async def get_upload(upload_id: str, services: ServicesDep) -> dict[str, Any]:
    path, meta = services.store.upload(upload_id)
    log = await services.run(_load, services, path, meta["filename"], None)
    return {"upload_id": upload_id, "filename": meta["filename"], "preview": _preview(log, path)}


@router.post("/uploads/{upload_id}/confirm", status_code=201, summary="Store a previewed upload")
async def confirm_upload(
    upload_id: str, services: ServicesDep, body: Annotated[ConfirmRequest, Body()]
) -> dict[str, Any]:
    """Load the kept file again with ``mapping`` (or the detected one) and store it."""
    store = services.store
    path, meta = store.upload(upload_id)
    hit = _parsed(services, upload_id, body.mapping)
    if hit is None:
        log = await services.run(_load, services, path, meta["filename"], body.mapping)
    else:
        log, allan = hit
    preview = _preview(log, path)
    label = body.name or meta["filename"]
    stored = await services.run(store.add_dataset, log, label, None, body.mapping is not None)
    if hit is not None:
        services.allan_pending[stored["id"]] = allan
    return {"dataset": stored, "preview": preview}


@router.delete("/uploads/{upload_id}", status_code=204, summary="Discard a previewed upload")
async def discard_upload(upload_id: str, services: ServicesDep) -> Response:
    services.store.upload(upload_id)
    services.store.drop_upload(upload_id)
    services.parsed.pop(upload_id, None)
    return Response(status_code=204)


@router.get("/datasets", summary="Every stored dataset, newest first")
async def list_datasets(services: ServicesDep) -> dict[str, Any]:
    return {"datasets": services.store.datasets()}


@router.get("/datasets/{dataset_id}", summary="Metadata of one dataset and its runs")
async def get_dataset(dataset_id: str, services: ServicesDep) -> dict[str, Any]:
    meta = services.store.dataset(dataset_id)
    runs = services.store.runs(dataset_id)
    meta["runs"] = [
        {"id": r["id"], "status": r["status"], "created": r["created"], "request": r["request"]}
        for r in runs
    ]
    return meta


@router.delete("/datasets/{dataset_id}", status_code=204, summary="Delete a dataset and its runs")
async def delete_dataset(dataset_id: str, services: ServicesDep) -> Response:
    await services.run(services.store.delete_dataset, dataset_id)
    services.allan_locks.pop(dataset_id, None)
    services.allan_pending.pop(dataset_id, None)
    return Response(status_code=204)


async def _allan(services: Services, dataset_id: str) -> dict[str, Any]:
    store = services.store
    cached = store.allan_cache(dataset_id)
    if cached is not None:
        return cached
    pending = services.allan_pending.get(dataset_id)
    if pending is not None:  # started by the dry run of this upload
        try:
            result = await pending
        except InputError:
            services.allan_pending.pop(dataset_id, None)
            raise
        except Exception:  # computed again below, where a failure is reported as usual
            services.allan_pending.pop(dataset_id, None)
        else:
            if services.allan_pending.pop(dataset_id, None) is not None:
                await services.run(store.set_allan_cache, dataset_id, result)
            return result
    lock = services.allan_locks.setdefault(dataset_id, asyncio.Lock())
    async with lock:  # one computation per dataset, however many tabs ask at once
        cached = store.allan_cache(dataset_id)
        if cached is not None:
            return cached

        def compute() -> dict[str, Any]:
            result = _timed_allan(store.arrays(dataset_id).log)
            store.set_allan_cache(dataset_id, result)
            return result

        return await services.run(compute)


@router.get(
    "/datasets/{dataset_id}/allan", summary="Allan deviation per sensor and axis + noise fit"
)
async def get_allan(dataset_id: str, services: ServicesDep) -> dict[str, Any]:
    check_id(dataset_id, "dataset")
    services.store.dataset(dataset_id)
    return await _allan(services, dataset_id)


@router.get(
    "/datasets/{dataset_id}/allan/kalibr.yaml",
    response_class=PlainTextResponse,
    summary="Kalibr-style imu.yaml from the noise fit",
)
async def get_kalibr(dataset_id: str, services: ServicesDep) -> PlainTextResponse:
    meta = services.store.dataset(dataset_id)
    result = await _allan(services, dataset_id)
    text = result.get("kalibr_yaml")
    if not text:
        reason = result.get("kalibr_note") or "the log needs an accelerometer and a gyroscope"
        raise InputError(f"no Kalibr file for this log: {reason}", 400)
    stem = "".join(c if c.isalnum() or c in "-_" else "_" for c in meta["name"])[:60]
    return PlainTextResponse(
        text,
        media_type="application/x-yaml",
        headers={"Content-Disposition": f'attachment; filename="{stem or "imu"}-imu.yaml"'},
    )


@router.post(
    "/datasets/{dataset_id}/filter",
    response_model=RunCreated,
    summary="Filter the whole log and estimate attitude: a run (a job when the log is long)",
)
async def create_run(
    dataset_id: str,
    services: ServicesDep,
    response: Response,
    body: Annotated[FilterRequest | None, Body()] = None,
) -> RunCreated:
    """Returns 201 with the finished run for short logs, 202 with a job id for long ones."""
    store = services.store
    meta = store.dataset(dataset_id)
    req = (body or FilterRequest.model_validate({})).as_dict()
    # the best-for-attitude search runs the estimator tens of times: always a job
    long_log = meta["n"] > services.settings.job_threshold_samples or req["preset"] == analysis.BEST
    from imulab.service.jobs import JobContext

    if long_log:
        from imulab.service.store import new_id

        job_id = new_id()
        run_id = store.add_run(dataset_id, req, job_id)

        def job(ctx: JobContext) -> None:
            analysis.run_filter(store, dataset_id, run_id, req, ctx.progress)

        services.jobs.submit(
            "filter",
            job,
            dataset_id=dataset_id,
            run_id=run_id,
            job_id=job_id,
            on_cancel=lambda: store.set_run_status(run_id, "cancelled"),
            on_error=lambda msg: store.set_run_status(run_id, "failed", msg),
        )
        response.status_code = 202
        return RunCreated(run_id=run_id, job_id=job_id, status="queued")
    run_id = store.add_run(dataset_id, req, None)

    def immediate() -> None:
        try:
            analysis.run_filter(store, dataset_id, run_id, req, lambda f, m: None)
        except Exception as exc:
            store.set_run_status(run_id, "failed", str(exc))
            raise

    await services.run(immediate)
    response.status_code = 201
    return RunCreated(run_id=run_id, job_id=None, status="done", run=store.run(run_id))


@router.post("/datasets/{dataset_id}/preview", summary="Re-filter only the visible window, now")
async def preview(
    dataset_id: str, services: ServicesDep, body: Annotated[PreviewRequest, Body()]
) -> JSONResponse:
    """The decimated filtered window with the given tuning; ``server_ms`` is the compute time."""
    services.store.dataset(dataset_id)
    if body.preset == analysis.BEST:
        raise InputError(
            "best-for-attitude is a search over the whole log: run it with POST /filter; "
            "preview with the cutoffs it found"
        )
    result = await services.run(
        analysis.preview, services.store, services.tunings, dataset_id, body.model_dump()
    )
    return JSONResponse(result, headers={"Server-Timing": f"compute;dur={result['server_ms']}"})


@router.get("/datasets/{dataset_id}/window", summary="Decimated raw / filtered / attitude series")
async def get_window(
    dataset_id: str,
    services: ServicesDep,
    channels: Annotated[str, Query(description="comma separated: acc_x,...,mag_z,roll,pitch,yaw")],
    t0: Annotated[float | None, Query(description="start, s")] = None,
    t1: Annotated[float | None, Query(description="end, s")] = None,
    points: Annotated[int, Query(ge=4, le=20000, description="points per series")] = 2000,
    run: Annotated[str | None, Query(description="run id for the filtered series")] = None,
) -> JSONResponse:
    names = [c.strip() for c in channels.split(",") if c.strip()]
    if not names:
        raise InputError("channels is empty; e.g. channels=acc_x,gyr_x")
    if len(names) > 32:
        raise InputError("at most 32 channels per window request")
    if run is not None:
        check_id(run, "run")
    services.store.dataset(dataset_id)
    result = await services.run(
        analysis.window, services.store, dataset_id, names, t0, t1, points, run
    )
    return JSONResponse(result, headers={"Server-Timing": f"compute;dur={result['server_ms']}"})


@router.get("/datasets/{dataset_id}/runs", summary="Runs of one dataset, newest first")
async def list_runs(dataset_id: str, services: ServicesDep) -> dict[str, Any]:
    return {"runs": services.store.runs(dataset_id)}
