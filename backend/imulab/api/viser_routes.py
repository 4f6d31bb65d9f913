"""The 3D attitude view, same-origin: viser's client page, a websocket relay, cursor sync, export.

Routes (``create_router(settings, get_attitude)``):

- ``GET /viser/{dataset_id}/``: viser's single-file web client (from the installed wheel). It
  connects its websocket to its own URL without the trailing slash, ``/viser/{dataset_id}``
  (``/viser/{dataset_id}/ws`` is accepted too). Loading the page also rebuilds the dataset's
  view when ``get_attitude`` now returns other tracks (a finished run), keeping the cursor.
- ``WS /viser/{dataset_id}``: relays frames both ways to that dataset's viser server on
  127.0.0.1 (never reachable from outside). It accepts the client's ``viser-v<version>``
  subprotocol and offers the same upstream (viser rejects a connection without it). viser
  checks no Origin, so the relay does: a cross-origin page is refused, and when
  ``settings.token`` is set the token must come as ``?token=``, ``Authorization: Bearer`` or the
  ``imulab_token`` cookie that the page route sets for its own path.
- ``GET|POST /api/v1/datasets/{dataset_id}/cursor``: the shared time cursor ({"t": seconds},
  optionally "playing" and "speed"); the plots POST it when the user clicks or scrubs.
- ``GET /api/v1/datasets/{dataset_id}/cursor/events``: Server-Sent Events, one JSON object
  ``{"t", "source", "playing", "speed"}`` per cursor move made in the 3D view (slider or
  playback; ``source`` is "viser") for the dashboard to move its plots' cursor
  (frontend/viz3d.js); the first event is the current state (``source`` "state").
- ``GET /api/v1/datasets/{dataset_id}/attitude3d.html``: a standalone HTML playback (viser's
  scene serializer), downloaded as a file that opens with no server.
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from collections.abc import AsyncIterator
from pathlib import Path
from typing import Annotated, Any, Protocol
from urllib.parse import quote, urlsplit

import viser
import websockets
import websockets.asyncio.client
from fastapi import APIRouter, Depends, HTTPException, Query, Request, WebSocket
from fastapi.responses import HTMLResponse, RedirectResponse, Response, StreamingResponse
from pydantic import BaseModel, ConfigDict, Field
from starlette.concurrency import run_in_threadpool
from starlette.websockets import WebSocketDisconnect

from imulab.api.deps import (
    TOKEN_COOKIE,
    StreamSlots,
    request_token_ok,
    token_ok,
    token_refusal,
)
from imulab.errors import InputError
from imulab.service.store import ID_RE
from imulab.viz import scene as sc
from imulab.viz.server import (
    VIEW_SECRET_HEADER,
    AttitudeSource,
    AttitudeView,
    CursorFeed,
    ViserHub,
)

CLIENT_HTML = Path(viser.__file__).resolve().parent / "client" / "build" / "index.html"
SSE_KEEPALIVE = 15.0  # s between keep-alive comments on an idle event stream
SSE_MAX_RATE = 20.0  # most cursor events a second per stream (the newest position is sent)


class _HasToken(Protocol):
    @property
    def token(self) -> str | None: ...


class CursorRequest(BaseModel):
    """Move the shared cursor: ``t`` in seconds of the log; optionally play/pause and speed."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    t: float = Field(description="time in seconds of the log (clamped to the log's span)")
    playing: bool | None = Field(default=None, description="start (true) or pause (false)")
    speed: float | None = Field(default=None, gt=0.0, le=64.0, description="playback rate")


class CursorResponse(BaseModel):
    t: float = Field(description="time in seconds of the log")
    source: str = Field(description='who moved it: "viser", "api" or "state"')
    playing: bool
    speed: float
    t_min: float = Field(description="first time of the attitude tracks, s")
    t_max: float = Field(description="last time of the attitude tracks, s")


def create_router(
    settings: _HasToken,
    get_attitude: AttitudeSource,
    max_views: int = 4,
    max_streams: int = 256,
) -> APIRouter:
    """The router of the 3D view; its lifespan stops the viser servers on shutdown.

    Parameters
    ----------
    settings:
        The service settings (``settings.token``: when set, every route here requires it).
    get_attitude:
        ``get_attitude(dataset_id) -> {name: (t (n,) s, q (n, 4) wxyz sensor->ENU)}`` with
        names among "reference", "raw", "filtered" (or an estimator's name), at most three;
        raises LookupError (KeyError) or InputError(status_code=404) for an unknown dataset.
        Called from a worker thread, never on the event loop.
    max_views:
        How many datasets keep a live viser server at once (least recently used stopped).
    max_streams:
        Most cursor event streams open at once (503 beyond).
    """
    hub = ViserHub(get_attitude, max_views=max_views)
    token = settings.token or None
    streams = StreamSlots(max_streams)

    @contextlib.asynccontextmanager
    async def lifespan(_app: Any) -> AsyncIterator[None]:
        try:
            yield
        finally:
            await run_in_threadpool(hub.close)

    router = APIRouter(lifespan=lifespan)
    router.hub = hub  # type: ignore[attr-defined]

    def require_token(request: Request) -> None:
        if not request_token_ok(token, request):
            raise HTTPException(status_code=401, detail=token_refusal(request))

    async def get_view(dataset_id: str, refresh: bool = False) -> AttitudeView:
        _check_id(dataset_id)
        try:
            return await run_in_threadpool(hub.refresh if refresh else hub.view, dataset_id)
        except LookupError as exc:
            raise HTTPException(404, detail=f"unknown dataset {dataset_id!r}") from exc
        except InputError as exc:
            raise HTTPException(exc.status_code, detail=str(exc)) from exc

    auth = [Depends(require_token)]

    @router.get("/viser/{dataset_id}", include_in_schema=False, dependencies=auth)
    async def viser_page_redirect(dataset_id: str, request: Request) -> RedirectResponse:
        _check_id(dataset_id)
        query = f"?{request.url.query}" if request.url.query else ""
        return RedirectResponse(f"{request.url.path}/{query}", status_code=307)

    @router.get(
        "/viser/{dataset_id}/",
        response_class=HTMLResponse,
        dependencies=auth,
        summary="The 3D attitude view of a dataset (viser's web client, same origin)",
    )
    async def viser_page(
        dataset_id: str, token_q: Annotated[str | None, Query(alias="token")] = None
    ) -> HTMLResponse:
        # 404 here rather than a client that never connects; a page load also picks up new
        # tracks (a finished run adds or replaces the estimates)
        await get_view(dataset_id, refresh=True)
        html = await run_in_threadpool(_client_html)
        response = HTMLResponse(html, headers={"Cache-Control": "no-cache"})
        if token is not None and token_q is not None and token_ok(token, None, token_q, None):
            # The websocket handshake cannot carry a header or this page's query: a cookie
            # scoped to this view's path can.
            response.set_cookie(
                TOKEN_COOKIE,
                quote(token_q, safe=""),
                path=f"/viser/{dataset_id}",
                httponly=True,
                samesite="strict",
            )
        return response

    async def relay(websocket: WebSocket, dataset_id: str) -> None:
        if not ID_RE.fullmatch(dataset_id):
            await websocket.close(code=1008, reason="bad dataset id")
            return
        headers = websocket.headers
        if not _same_origin(headers.get("origin"), headers.get("host")):
            await websocket.close(code=1008, reason="cross-origin websocket refused")
            return
        if not token_ok(
            token,
            headers.get("authorization"),
            websocket.query_params.get("token"),
            websocket.cookies.get(TOKEN_COOKIE),
        ):
            await websocket.close(code=1008, reason="missing or wrong access token")
            return
        try:
            view = await run_in_threadpool(hub.view, dataset_id)
        except (LookupError, InputError):
            await websocket.close(code=1008, reason=f"unknown dataset {dataset_id!r}")
            return
        offered = [p for p in websocket.scope.get("subprotocols", []) if p.startswith("viser-v")]
        try:
            upstream = await websockets.asyncio.client.connect(
                f"ws://{view.server.get_host()}:{view.port}/",
                additional_headers={VIEW_SECRET_HEADER: view.secret},
                subprotocols=[websockets.Subprotocol(p) for p in offered] or None,
                max_size=None,
                compression=None,
                open_timeout=10,
                ping_interval=None,
            )
        except (OSError, websockets.exceptions.WebSocketException, TimeoutError):
            await websocket.close(code=1011, reason="3D view unavailable")
            return
        await websocket.accept(subprotocol=upstream.subprotocol)
        await _pump(websocket, upstream)

    @router.websocket("/viser/{dataset_id}")
    async def viser_ws(websocket: WebSocket, dataset_id: str) -> None:
        await relay(websocket, dataset_id)

    @router.websocket("/viser/{dataset_id}/ws")
    async def viser_ws_alias(websocket: WebSocket, dataset_id: str) -> None:
        await relay(websocket, dataset_id)

    def _cursor_response(view: AttitudeView, event: Any) -> CursorResponse:
        return CursorResponse(**event.as_dict(), t_min=view.t_min, t_max=view.t_max)

    @router.get(
        "/api/v1/datasets/{dataset_id}/cursor",
        response_model=CursorResponse,
        dependencies=auth,
        summary="The shared time cursor of the plots and the 3D view",
    )
    async def get_cursor(dataset_id: str) -> CursorResponse:
        view = await get_view(dataset_id)
        return _cursor_response(view, view.state())

    @router.post(
        "/api/v1/datasets/{dataset_id}/cursor",
        response_model=CursorResponse,
        dependencies=auth,
        summary="Move the shared time cursor (the plots call this on click / scrub)",
    )
    async def post_cursor(dataset_id: str, body: CursorRequest) -> CursorResponse:
        view = await get_view(dataset_id)
        try:
            event = await run_in_threadpool(
                view.set_cursor, body.t, "api", body.playing, body.speed
            )
        except InputError as exc:
            raise HTTPException(422, detail=str(exc)) from exc
        return _cursor_response(view, event)

    @router.get(
        "/api/v1/datasets/{dataset_id}/cursor/events",
        dependencies=auth,
        summary="Server-Sent Events: cursor moves made in the 3D view (slider, playback)",
        response_class=StreamingResponse,
    )
    async def cursor_events(dataset_id: str, request: Request) -> StreamingResponse:
        view = await get_view(dataset_id)
        streams.check()
        feed = CursorFeed(asyncio.get_running_loop())

        def forward(event: Any) -> None:
            if event.source == "viser":
                feed.push(event)

        async def stream() -> AsyncIterator[str]:
            unsubscribe = view.subscribe(forward)
            streams.opened()
            try:
                yield _sse(view.state().as_dict())
                while not await request.is_disconnected():
                    event = await feed.next(timeout=SSE_KEEPALIVE)
                    yield ": keep-alive\n\n" if event is None else _sse(event.as_dict())
                    # at most SSE_MAX_RATE events a second: during playback the feed keeps
                    # only the newest position, so a stream costs the same at any frame rate
                    await asyncio.sleep(1.0 / SSE_MAX_RATE)
            finally:
                unsubscribe()
                streams.closed()

        return StreamingResponse(
            stream(),
            media_type="text/event-stream",
            headers={"Cache-Control": "no-cache", "X-Accel-Buffering": "no"},
        )

    @router.get(
        "/api/v1/datasets/{dataset_id}/attitude3d.html",
        response_class=HTMLResponse,
        dependencies=auth,
        summary="Standalone HTML playback of the attitude (opens with no server)",
    )
    async def export_attitude_html(
        dataset_id: str,
        fps: Annotated[float, Query(gt=0.0, le=120.0, description="frames per second")] = 30.0,
        max_frames: Annotated[int, Query(ge=2, le=20000)] = 3000,
    ) -> Response:
        _check_id(dataset_id)
        try:
            tracks = await run_in_threadpool(hub.tracks, dataset_id)
        except LookupError as exc:
            raise HTTPException(404, detail=f"unknown dataset {dataset_id!r}") from exc
        except InputError as exc:
            raise HTTPException(exc.status_code, detail=str(exc)) from exc
        html = await run_in_threadpool(sc.export_html, tracks, fps, max_frames)
        filename = f"{dataset_id}-attitude3d.html"
        return HTMLResponse(
            html, headers={"Content-Disposition": f'attachment; filename="{filename}"'}
        )

    return router


def _client_html() -> str:
    return CLIENT_HTML.read_text(encoding="utf-8")


def _check_id(dataset_id: str) -> None:
    if not ID_RE.fullmatch(dataset_id):
        raise HTTPException(404, detail=f"unknown dataset {dataset_id!r}")


def _same_origin(origin: str | None, host: str | None) -> bool:
    """True when there is no Origin (not a browser) or it names this server's host:port."""
    if origin is None:
        return True
    if host is None:
        return False
    return urlsplit(origin).netloc.lower() == host.lower()


def _sse(payload: dict[str, object]) -> str:
    return f"data: {json.dumps(payload)}\n\n"


async def _pump(websocket: WebSocket, upstream: websockets.asyncio.client.ClientConnection) -> None:
    """Copy frames both ways until either side closes; close the other with the same code."""

    async def downstream() -> tuple[int, str]:
        try:
            async for data in upstream:
                if isinstance(data, bytes):
                    await websocket.send_bytes(data)
                else:
                    await websocket.send_text(data)
        except websockets.exceptions.ConnectionClosed:
            pass
        code = upstream.close_code
        return (code, upstream.close_reason or "") if code is not None else (1011, "closed")

    async def upstream_pump() -> tuple[int, str]:
        try:
            while True:
                message = await websocket.receive()
                if message["type"] == "websocket.disconnect":
                    return (int(message.get("code", 1000)), "")
                if message.get("bytes") is not None:
                    await upstream.send(message["bytes"])
                elif message.get("text") is not None:
                    await upstream.send(message["text"])
        except (WebSocketDisconnect, websockets.exceptions.ConnectionClosed):
            return (1000, "")

    down = asyncio.create_task(downstream())
    up = asyncio.create_task(upstream_pump())
    done, pending = await asyncio.wait({down, up}, return_when=asyncio.FIRST_COMPLETED)
    for task in pending:
        task.cancel()
    await asyncio.gather(*pending, return_exceptions=True)
    if down in done:
        code, reason = down.result()
        with contextlib.suppress(Exception):
            await websocket.close(code=code if code not in (1005, 1006) else 1011, reason=reason)
    await upstream.close()
