"""/api/v1/datasets and /api/v1/uploads: upload, preview and confirm, list, metadata, analyses."""

from __future__ import annotations

import asyncio
import dataclasses
import json
import logging
import math
import time
import unicodedata
from pathlib import Path
from typing import Annotated, Any

import numpy as np
from fastapi import APIRouter, Body, Query, Request, Response
from fastapi.responses import JSONResponse, PlainTextResponse

from imulab.api.deps import Services, ServicesDep
from imulab.api.schemas import (
    ConfirmRequest,
    FilterRequest,
    PendingUploads,
    PreviewRequest,
    RunCreated,
    StoredUpload,
    UploadAnswer,
)
from imulab.api.upload import BodyDeadline, clean_filename, receive_to_file, sniff_columns
from imulab.core.log import ImuLog
from imulab.errors import InputError, OverLimit
from imulab.io.loader import load
from imulab.io.timebase import MAX_RATE_HZ, MIN_RATE_HZ
from imulab.io.unit_checks import check_unit_override
from imulab.service.allan import allan_summary
from imulab.service.jobs import JobContext
from imulab.service.preview import preview as preview_window
from imulab.service.runs import BEST, run_filter
from imulab.service.settings import TEXT_BYTES_PER_ROW
from imulab.service.store import capped_warnings, channel_names, check_id, new_id
from imulab.service.window import window as read_window

router = APIRouter(tags=["datasets"])
logger = logging.getLogger("imulab.api")

UNIT_CHOICES = {
    "t": ["s", "ms", "us", "ns"],
    "acc": ["m/s^2", "g", "mg"],
    "gyr": ["rad/s", "deg/s", "mdeg/s", "mrad/s"],
    "mag": ["uT", "nT", "mT", "T", "gauss", "mgauss"],
}


"""The sample rates accepted (Hz): a time base outside them is a wrong unit or a broken clock."""
MAX_MAPPING_KEYS = 64

# Cyrillic and Greek letters that look like the Latin ones of channel names (acc_x, gyr_y, ...)
_LOOKALIKES = str.maketrans("асеорхуіјѕԁɡαορτυνκх", "aceopxyijsdgaoptuvkx")


def _parse_mapping(text: str | None) -> dict[str, Any] | None:
    if text is None or not text.strip():
        return None
    try:
        value = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"mapping is not valid JSON: {exc.msg} at character {exc.pos}") from None
    except RecursionError:
        raise InputError("mapping is nested too deeply: it is one flat JSON object") from None
    return check_mapping(value)


def check_mapping(value: Any) -> dict[str, Any] | None:
    """``value`` if it is a mapping the loader can use, else InputError naming the problem.

    An object of channel -> column name (or index, or null), with ``"units"`` an object of
    group -> unit, ``"rate"`` a finite sample rate in [MIN_RATE_HZ, MAX_RATE_HZ] Hz,
    ``"columns"`` the names of a headerless file's columns and ``"frame"`` "enu" or "ned".
    """
    if value is None:
        return None
    example = '{"acc_x": "AccX", "units": {"acc": "g"}}'
    if not isinstance(value, dict) or len(value) > MAX_MAPPING_KEYS:
        raise InputError(
            f"mapping must be a JSON object of at most {MAX_MAPPING_KEYS} keys, e.g. {example}"
        )
    for key, v in value.items():
        if key == "units":
            if not isinstance(v, dict) or not all(isinstance(u, str) for u in v.values()):
                raise InputError('mapping "units" must be an object of unit names: {"acc": "g"}')
        elif key == "rate":
            _check_rate(v, "mapping rate")
        elif key == "columns":
            if not isinstance(v, list) or not all(isinstance(c, str) for c in v):
                raise InputError('mapping "columns" must be a list of column names: ["t", "_"]')
            if len(v) > MAX_MAPPING_KEYS:
                raise InputError(f'mapping "columns" names at most {MAX_MAPPING_KEYS} columns')
        elif key == "frame":
            if v not in ("enu", "ned"):
                raise InputError('mapping "frame" must be "enu" or "ned"')
        elif not (v is None or isinstance(v, (str, int))) or isinstance(v, bool):
            raise InputError(f"mapping {key!r} must be a column name, a column index or null")
    return value


def _check_rate(rate: Any, what: str) -> None:
    ok = isinstance(rate, (int, float)) and not isinstance(rate, bool)
    if not ok or not math.isfinite(rate) or not MIN_RATE_HZ <= rate <= MAX_RATE_HZ:
        raise InputError(
            f"{what} must be a number of Hz in [{MIN_RATE_HZ:g}, {MAX_RATE_HZ:g}], got {rate!r}"
        )


def check_time_base(log: ImuLog, name: str) -> None:
    """InputError 400 unless the log's time is finite and its rate a plausible number of Hz."""
    if not (math.isfinite(log.duration) and bool(np.all(np.isfinite(log.t)))):
        raise InputError(f"{name}: the time column is not finite everywhere")
    _check_rate(log.rate, f"{name}: the sample rate (1 / median time step)")


def _skeleton(name: str) -> str:
    """``name`` as plain ASCII would read it: NFKC (fullwidth -> ASCII), look-alikes replaced."""
    return unicodedata.normalize("NFKC", name).lower().translate(_LOOKALIKES)


def lookalike_warnings(columns: list[str], used: set[str]) -> list[str]:
    """A warning for each unused column whose name is not plain ASCII but reads as ASCII
    (``ａｃｃ_x`` in fullwidth letters, ``аcc_x`` with a Cyrillic a): the reader did not take
    it for a channel, so a sensor may be missing."""
    out = []
    for col in columns:
        if col in used or col.isascii():
            continue
        plain = _skeleton(col)
        if plain.isascii() and any(ch.isalpha() for ch in plain):
            scripts = sorted({unicodedata.name(ch, "?").split()[0] for ch in col if ch.isalpha()})
            out.append(
                f"column {col[:60]!r} is not plain ASCII ({', '.join(scripts)} letters) but reads "
                f"as {plain[:60]!r}: not used as a channel; rename it or pass a mapping"
            )
    return out


#: What a user refused for a limit of the server's can do: raise it, or stream the Allan deviation.
LIMIT_HINT = (
    "The limits are the server's: imulab serve --max-samples N (IMULAB_MAX_SAMPLES; the text may "
    f"be {TEXT_BYTES_PER_ROW} bytes a sample) and --max-upload-mb M (IMULAB_MAX_UPLOAD_MB); "
    "`imulab allan FILE` computes the Allan deviation without them (a Parquet log in bounded "
    "memory)."
)


def _load(services: Services, path: Path, filename: str, mapping: dict[str, Any] | None) -> ImuLog:
    settings = services.settings
    limit = settings.max_samples
    try:
        log = load(
            path,
            mapping=mapping,
            filename=filename,
            max_rows=limit,
            max_bytes=settings.max_text_bytes,
        )
    except OverLimit as exc:
        raise InputError(f"{exc}. {LIMIT_HINT}", 413) from None
    except InputError:
        raise
    except RecursionError:
        raise InputError(f"{filename}: nested too deeply to be read as a log") from None
    except Exception as exc:  # whatever a user's bytes trip in the reader is a 400, not a 500
        logger.warning("loader failed on %s: %s: %s", filename, type(exc).__name__, exc)
        raise InputError(f"{filename}: cannot be read as a CSV log ({exc})") from None
    if log.n > limit:
        raise InputError(
            f"{filename}: {log.n} samples, more than the limit of {limit}. {LIMIT_HINT}", 413
        )
    check_time_base(log, filename)
    check_unit_override(log, mapping)
    columns = sniff_columns(path)
    used = {v for v in log.mapping.values() if isinstance(v, str)}
    extra = lookalike_warnings(columns, used)
    warnings = [*extra, *log.warnings]
    return dataclasses.replace(log, warnings=tuple(capped_warnings(warnings)))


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
    result = allan_summary(log)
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
    response_model=UploadAnswer,
    response_model_exclude_unset=True,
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
    settings = services.settings
    if dry_run:
        _check_quota(services, 0)
    upload_id, part = store.new_upload_path()
    deadline = BodyDeadline(settings.body_idle_s, settings.min_body_rate, settings.body_grace_s)
    try:
        got = await receive_to_file(request, part, settings.max_upload_bytes, deadline)
        fname = (
            clean_filename(got.fields.get("filename") or got.filename or filename) or "upload.csv"
        )
        chosen = _parse_mapping(got.fields.get("mapping") or mapping)
        log = await services.run(_load, services, part, fname, chosen)
        preview = _preview(log, part)
        if dry_run:
            _check_quota(services, got.size)
            store.keep_upload(upload_id, part, fname)
            _remember_parsed(services, upload_id, chosen, log)
            response.status_code = 200
            return {"upload_id": upload_id, "filename": fname, "preview": preview}
        label = (got.fields.get("name") or name or fname)[:200]
        meta = await services.run(store.add_dataset, log, label, None, chosen is not None)
        return {"dataset": meta, "preview": preview}
    finally:
        part.unlink(missing_ok=True)


def _check_quota(services: Services, size: int) -> None:
    """429 when one more dry run of ``size`` bytes would pass the quota of waiting uploads."""
    settings = services.settings
    pending = services.store.pending_uploads()
    held = sum(int(p.get("size", 0)) for p in pending)
    if len(pending) >= settings.max_pending_uploads or held + size > settings.max_pending_bytes:
        raise InputError(
            f"{len(pending)} uploads ({held} bytes) already wait for confirmation, the most this "
            f"server keeps is {settings.max_pending_uploads} ({settings.max_pending_bytes} "
            "bytes): confirm or discard one (DELETE /uploads/{id}), or wait for them to expire",
            429,
        )


@router.get(
    "/uploads",
    response_model=PendingUploads,
    summary="Dry-run uploads waiting for confirmation, oldest first",
)
async def list_uploads(services: ServicesDep) -> PendingUploads:
    settings = services.settings
    pending = [
        p
        for p in await services.run(services.store.pending_uploads)
        if time.time() - p["created"] <= settings.upload_ttl_s
    ]
    for p in pending:
        p["expires"] = p["created"] + settings.upload_ttl_s
    return PendingUploads.model_validate(
        {
            "uploads": pending,
            "max_uploads": settings.max_pending_uploads,
            "max_bytes": settings.max_pending_bytes,
        }
    )


@router.get(
    "/uploads/{upload_id}",
    response_model=UploadAnswer,
    response_model_exclude_unset=True,
    summary="The preview of an upload waiting for confirmation",
)
async def get_upload(upload_id: str, services: ServicesDep) -> dict[str, Any]:
    path, meta = services.store.upload(upload_id, services.settings.upload_ttl_s)
    log = await services.run(_load, services, path, meta["filename"], None)
    return {"upload_id": upload_id, "filename": meta["filename"], "preview": _preview(log, path)}


@router.post(
    "/uploads/{upload_id}/confirm",
    status_code=201,
    response_model=StoredUpload,
    summary="Store a previewed upload (once: a repeated confirm returns the same dataset)",
)
async def confirm_upload(
    upload_id: str,
    services: ServicesDep,
    response: Response,
    body: Annotated[ConfirmRequest, Body()],
) -> dict[str, Any]:
    """Load the kept file again with ``mapping`` (or the detected one) and store it.

    Confirming is idempotent: a second confirm of the same upload (a double click, a retried
    request) answers 200 with the dataset the first one stored, and stores nothing."""
    check_id(upload_id, "upload")
    lock = services.confirm_locks.setdefault(upload_id, asyncio.Lock())
    try:
        async with lock:
            return await _confirm_once(upload_id, services, response, body)
    finally:
        if not lock.locked():
            services.confirm_locks.pop(upload_id, None)


async def _confirm_once(
    upload_id: str, services: ServicesDep, response: Response, body: ConfirmRequest
) -> dict[str, Any]:
    store = services.store
    earlier = store.confirmed(upload_id)
    if earlier is not None:
        stored = store.dataset(earlier)
        response.status_code = 200
        return {"dataset": stored, "preview": None, "already_confirmed": True}
    path, meta = store.upload(upload_id, services.settings.upload_ttl_s)
    check_mapping(body.mapping)
    hit = _parsed(services, upload_id, body.mapping)
    if hit is None:
        log = await services.run(_load, services, path, meta["filename"], body.mapping)
    else:
        log, allan = hit
    preview = _preview(log, path)
    label = body.name or meta["filename"]
    stored = await services.run(store.add_dataset, log, label, None, body.mapping is not None)
    await services.run(store.mark_confirmed, upload_id, stored["id"])
    services.parsed.pop(upload_id, None)
    if hit is not None:
        services.allan_pending[stored["id"]] = allan
    return {"dataset": stored, "preview": preview, "already_confirmed": False}


@router.delete("/uploads/{upload_id}", status_code=204, summary="Discard a previewed upload")
async def discard_upload(upload_id: str, services: ServicesDep) -> Response:
    """Drop the kept file (or, once confirmed, the record of that confirmation)."""
    if services.store.confirmed(upload_id) is None:
        services.store.upload(upload_id, services.settings.upload_ttl_s)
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
async def delete_dataset(dataset_id: str, services: ServicesDep, request: Request) -> Response:
    await services.run(services.store.delete_dataset, dataset_id)
    services.allan_locks.pop(dataset_id, None)
    services.allan_pending.pop(dataset_id, None)
    if services.tracks is not None:
        services.tracks.invalidate(dataset_id)
    hub = getattr(request.app.state, "viser_hub", None)
    if hub is not None:  # its 3D view stops: the relay's websockets close, cursors answer 404
        await services.run(hub.invalidate, dataset_id)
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
    long_log = meta["n"] > services.settings.job_threshold_samples or req["preset"] == BEST
    if long_log:
        job_id = new_id()
        run_id = store.add_run(dataset_id, req, job_id)

        def job(ctx: JobContext) -> None:
            run_filter(store, dataset_id, run_id, req, ctx.progress)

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
            run_filter(store, dataset_id, run_id, req, lambda f, m: None)
        except (InputError, ValueError) as exc:  # refused parameters: no run is kept
            store.delete_run(run_id)
            raise InputError(f"filter refused: {exc}", getattr(exc, "status_code", 400)) from None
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
    if body.preset == BEST:
        raise InputError(
            "best-for-attitude is a search over the whole log: run it with POST /filter; "
            "preview with the cutoffs it found"
        )
    result = await services.run(
        preview_window, services.store, services.tunings, dataset_id, body.model_dump()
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
    result = await services.run(read_window, services.store, dataset_id, names, t0, t1, points, run)
    return JSONResponse(result, headers={"Server-Timing": f"compute;dur={result['server_ms']}"})


@router.get("/datasets/{dataset_id}/runs", summary="Runs of one dataset, newest first")
async def list_runs(dataset_id: str, services: ServicesDep) -> dict[str, Any]:
    return {"runs": services.store.runs(dataset_id)}
