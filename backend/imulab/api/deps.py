"""Dependencies of the routers: the long-lived objects the app's lifespan owns, and the token."""

from __future__ import annotations

import asyncio
import secrets
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Annotated, Any, TypeVar
from urllib.parse import unquote

from fastapi import Depends, HTTPException, Request

from imulab.service.jobs import JobManager
from imulab.service.preview import TuningCache
from imulab.service.settings import Settings
from imulab.service.store import Store

T = TypeVar("T")


class StreamSlots:
    """A count of the open Server-Sent-Event streams, to refuse one past ``limit`` (503).

    Used on the event loop only (no lock). ``check`` runs in the route, ``opened`` / ``closed``
    in the stream itself, so a stream that never starts holds no slot.
    """

    def __init__(self, limit: int) -> None:
        self.limit = limit
        self.active = 0

    def check(self) -> None:
        if self.active >= self.limit:
            raise HTTPException(503, f"too many event streams open (the limit is {self.limit})")

    def opened(self) -> None:
        self.active += 1

    def closed(self) -> None:
        self.active -= 1


@dataclass
class Services:
    """What the lifespan creates and closes: reached by routes through ``get_services``."""

    settings: Settings
    store: Store
    jobs: JobManager
    pool: ThreadPoolExecutor
    tunings: TuningCache
    allan_locks: dict[str, asyncio.Lock]
    parsed: dict[str, tuple[str, Any, Any]] = field(default_factory=dict)
    allan_pending: dict[str, asyncio.Future[dict[str, Any]]] = field(default_factory=dict)
    streams: StreamSlots = field(default_factory=lambda: StreamSlots(256))
    tracks: Any = None  # imulab.service.tracks.TrackCache, when the 3D view is installed
    confirm_locks: dict[str, asyncio.Lock] = field(default_factory=dict)

    async def run(self, fn: Callable[..., T], *args: Any) -> T:
        """Run CPU work on the pool (the C core releases the GIL), never on the event loop."""
        loop = asyncio.get_running_loop()
        return await loop.run_in_executor(self.pool, lambda: fn(*args))


def get_services(request: Request) -> Services:
    services: Services | None = getattr(request.app.state, "services", None)
    if services is None:  # only outside the lifespan (a TestClient not used as a context)
        raise HTTPException(503, "the service is starting or stopping")
    return services


ServicesDep = Annotated[Services, Depends(get_services)]


TOKEN_COOKIE = "imulab_token"
"""The cookie the dashboard page (and the 3D view's page) keeps the token in, percent-encoded."""


def token_ok(
    expected: str | None, authorization: str | None, query: str | None, cookie: str | None
) -> bool:
    """The one token check of every route and websocket.

    The first credential present decides, in this order: an ``Authorization`` header (which
    must be ``Bearer <token>``), ``?token=`` (for what a browser cannot give a header: a link, an
    EventSource, a websocket), the ``imulab_token`` cookie. A wrong header is refused even beside
    a valid ``?token=``. Compared as UTF-8 bytes in constant time, so a non-ASCII token is
    simply wrong (401), never an error.
    """
    if not expected:
        return True
    if authorization is not None:
        scheme, _, value = authorization.partition(" ")
        given = value.strip() if scheme.lower() == "bearer" else ""
    elif query is not None:
        given = query
    else:
        given = unquote(cookie or "")  # the page stores it percent-encoded
    return secrets.compare_digest(_utf8(given), _utf8(expected))


QUERY_TOKEN_SUFFIXES = ("/events", "/export.csv", "/kalibr.yaml", "/attitude3d.html")
"""Routes a browser reaches without a way to set a header (EventSource, a download link): the
only ones where ``?token=`` counts, with the 3D view's page (an iframe) and websocket."""


def query_token_allowed(method: str, path: str) -> bool:
    """Whether ``?token=`` is accepted on this request (see ``QUERY_TOKEN_SUFFIXES``): a token in
    a URL lands in access logs and history, so only where nothing else works."""
    return method in ("GET", "HEAD") and (
        path.startswith("/viser/") or path.endswith(QUERY_TOKEN_SUFFIXES)
    )


def request_token_ok(expected: str | None, request: Request) -> bool:
    """:func:`token_ok` for an HTTP request: its header, its ``?token=`` where allowed, its
    cookie."""
    query = request.query_params.get("token")
    if not query_token_allowed(request.method, request.url.path):
        query = None
    return token_ok(
        expected,
        request.headers.get("authorization"),
        query,
        request.cookies.get(TOKEN_COOKIE),
    )


def _utf8(text: str) -> bytes:
    return text.encode("utf-8", "surrogatepass")


def check_token(request: Request) -> None:
    """When a token is configured, require it (see :func:`request_token_ok`); 401 otherwise."""
    if not request_token_ok(request.app.state.settings.token, request):
        raise HTTPException(401, token_refusal(request), headers={"WWW-Authenticate": "Bearer"})


def token_refusal(request: Request) -> str:
    """The message of a 401: says so when a ``?token=`` was sent where it does not count."""
    if "token" in request.query_params and not query_token_allowed(
        request.method, request.url.path
    ):
        return (
            "missing or wrong token: ?token= counts only on links and event streams; "
            "send Authorization: Bearer <token>"
        )
    return "missing or wrong token"
