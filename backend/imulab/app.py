"""The dashboard's web application: ``create_app(settings) -> FastAPI``.

Nothing is created at import time. The lifespan opens the store (SQLite catalog + Parquet in
``settings.data_dir``), the thread pool for CPU work and the job manager, stores the demo log when
the store is empty and ``settings.demo`` is set, and closes everything on shutdown. Routes reach
these objects through :func:`imulab.api.deps.get_services`.
"""

from __future__ import annotations

import asyncio
import importlib
import logging
from collections.abc import AsyncIterator
from concurrent.futures import ThreadPoolExecutor
from contextlib import asynccontextmanager

import numpy as np
from fastapi import Depends, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from starlette.exceptions import HTTPException as StarletteHTTPException
from starlette.requests import ClientDisconnect

from imulab import __version__
from imulab.api import datasets, fleet, meta, report, runs, spec, system, viser_routes
from imulab.api.deps import Services, StreamSlots, check_token
from imulab.api.docs import docs_router
from imulab.api.guard import BodyTooLarge, GuardMiddleware
from imulab.errors import InputError
from imulab.resources import frontend_dir
from imulab.service.jobs import JobManager
from imulab.service.preview import TuningCache
from imulab.service.settings import Settings
from imulab.service.store import Store
from imulab.service.tracks import TrackCache, attitude_tracks
from imulab.sim import demo_log, demo_static_log

log = logging.getLogger("imulab.app")

API_PREFIX = "/api/v1"
DEMO_ID = "demo"
DEMO_STATIC_ID = "demo-static"
MAX_DETAIL = 1000
"""Longest error message an answer carries (characters)."""
SWEEP_S = 60.0
"""Seconds between two sweeps of expired dry-run uploads."""


def _store_demo(store: Store) -> None:
    # the static noise recording first, so the moving log with its reference is the newest and
    # opens first; the static one is where the Allan panel shows the sensor's noise
    store.add_dataset(
        demo_static_log(),
        "demo: MPU-6050 at rest, 4 h (for the Allan deviation)",
        dataset_id=DEMO_STATIC_ID,
    )
    store.add_dataset(demo_log(), "demo: simulated MPU-6050 with reference", dataset_id=DEMO_ID)


def _warm_imports() -> None:
    """Import the numeric stack once in the background (scipy alone takes ~1 s cold), so the
    first upload does not pay for it."""
    for name in (
        "imulab.io.loader",
        "imulab.core.allan",
        "imulab.core.noise",
        "imulab.core.kalman",
        "imulab.core.attitude",
        "imulab.eval.metrics",
    ):
        try:
            importlib.import_module(name)
        except ImportError as exc:  # reported when the feature is used
            log.warning("could not import %s: %s", name, exc)


def _validation_detail(exc: RequestValidationError) -> str:
    parts = []
    for err in exc.errors()[:5]:
        loc = ".".join(str(x) for x in err.get("loc", ()) if x not in ("body", "query", "path"))
        msg = str(err.get("msg", "invalid value"))
        parts.append(f"{loc}: {msg}" if loc else msg)
    return "; ".join(parts) or "invalid request"


def _detail(text: object) -> str:
    """An error message for an answer: one line, at most ``MAX_DETAIL`` characters."""
    line = " ".join(str(text).split())
    return line if len(line) <= MAX_DETAIL else line[: MAX_DETAIL - 20] + " ... (truncated)"


async def _sweep_uploads(store: Store, ttl_s: float) -> None:
    """Delete expired dry-run uploads every ``SWEEP_S`` s while the server runs."""
    while True:
        await asyncio.sleep(SWEEP_S)
        try:
            await asyncio.to_thread(store.expire_uploads, ttl_s)
        except OSError as exc:  # a full or read-only disk: say so, try again later
            log.warning("could not sweep expired uploads: %s", exc)


def create_app(settings: Settings | None = None) -> FastAPI:
    """The FastAPI application for ``settings`` (defaults: ``Settings.from_env()``)."""
    settings = settings or Settings.from_env()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store = await asyncio.to_thread(
            Store, settings.data_dir, settings.cache_datasets, settings.cache_bytes
        )
        pool = ThreadPoolExecutor(
            max_workers=max(2, settings.max_concurrent_jobs), thread_name_prefix="imulab-cpu"
        )
        jobs = JobManager(store, settings.max_concurrent_jobs)
        services = Services(settings, store, jobs, pool, TuningCache(), {})
        services.streams = StreamSlots(settings.max_event_streams)
        services.tracks = TrackCache(store, jobs, attitude_tracks)
        pool.submit(_warm_imports)
        await asyncio.to_thread(store.expire_uploads, settings.upload_ttl_s)
        if settings.demo and store.is_empty():
            await services.run(_store_demo, store)
        app.state.services = services
        sweeper = asyncio.create_task(_sweep_uploads(store, settings.upload_ttl_s))
        try:
            yield
        finally:
            sweeper.cancel()
            app.state.services = None
            jobs.shutdown()
            pool.shutdown(wait=True, cancel_futures=True)
            store.close()

    app = FastAPI(
        title="imulab",
        version=__version__,
        summary="Allan deviation, Kalman filtering and attitude evaluation for IMU logs",
        docs_url=None,  # served from the installed Swagger UI below, or not at all
        redoc_url=None,
        openapi_url="/openapi.json",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.services = None
    app.state.frontend_dir = settings.frontend_dir or frontend_dir()

    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware,
            allow_origins=list(settings.cors_origins),
            allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["Authorization", "Content-Type"],
        )
    # outermost: the Host check and the cross-origin write refusal run before anything else
    app.add_middleware(
        GuardMiddleware,
        bind_host=settings.bind_host,
        extra_hosts=settings.allowed_hosts,
        cors_origins=settings.cors_origins,
    )

    @app.exception_handler(InputError)
    async def input_error(request: Request, exc: InputError) -> JSONResponse:
        # 413: the rest of the body is never read; closing the connection stops the client
        # from sending it (the server would otherwise drain it to keep the connection alive)
        closing = exc.status_code in (408, 413)
        headers = {"Connection": "close"} if closing else None
        return JSONResponse({"detail": _detail(exc)}, status_code=exc.status_code, headers=headers)

    @app.exception_handler(RequestValidationError)
    async def validation_error(request: Request, exc: RequestValidationError) -> JSONResponse:
        return JSONResponse({"detail": _detail(_validation_detail(exc))}, status_code=422)

    @app.exception_handler(BodyTooLarge)
    async def body_too_large(request: Request, exc: BodyTooLarge) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=413, headers={"Connection": "close"})

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        if isinstance(exc.__cause__, BodyTooLarge):  # FastAPI wraps it as "error parsing"
            return await body_too_large(request, exc.__cause__)
        return JSONResponse(
            {"detail": _detail(exc.detail)}, status_code=exc.status_code, headers=exc.headers
        )

    @app.exception_handler(ClientDisconnect)
    async def client_gone(request: Request, exc: ClientDisconnect) -> JSONResponse:
        # the client closed the connection mid-request: nobody reads an answer; one line
        log.info("client disconnected during %s %s", request.method, request.url.path)
        return JSONResponse({"detail": "client disconnected"}, status_code=400)

    @app.exception_handler(RecursionError)
    async def too_deep(request: Request, exc: RecursionError) -> JSONResponse:
        return JSONResponse({"detail": "the request body is nested too deeply"}, status_code=400)

    @app.exception_handler(Exception)
    async def internal_error(request: Request, exc: Exception) -> JSONResponse:
        log.exception("unhandled error on %s %s", request.method, request.url.path)
        return JSONResponse(
            {"detail": _detail(f"internal error: {type(exc).__name__}: {exc}")}, status_code=500
        )

    guard = [Depends(check_token)]
    # /health stays open: a container HEALTHCHECK or a probe has no token, and it tells only the
    # version, the limits and whether a token is required
    app.include_router(system.router, prefix=API_PREFIX)
    app.include_router(datasets.router, prefix=API_PREFIX, dependencies=guard)
    app.include_router(runs.router, prefix=API_PREFIX, dependencies=guard)
    app.include_router(meta.router, prefix=API_PREFIX, dependencies=guard)
    for extra in (spec.router, report.router, fleet.router):  # datasheets, reports, fleet
        app.include_router(extra, prefix=API_PREFIX, dependencies=guard)

    def get_attitude(dataset_id: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        services: Services | None = app.state.services
        if services is None:
            raise InputError("the service is not running", 404)
        return services.tracks.get(dataset_id)  # type: ignore[no-any-return]

    viser_router = viser_routes.create_router(
        settings, get_attitude, max_streams=settings.max_event_streams
    )
    app.include_router(viser_router)
    app.state.viser_hub = viser_router.hub  # type: ignore[attr-defined]
    app.state.viser_enabled = True
    docs = docs_router(app.title, app.openapi_url or "/openapi.json")
    if docs is not None:
        app.include_router(docs)
    app.include_router(system.static_router)
    static = app.state.frontend_dir
    if static.is_dir():
        app.mount("/static", StaticFiles(directory=static), name="static")
    return app
