"""The checks every request passes before a route: the Host it names, where a write comes
from, and the headers every response carries.

- **Host** (DNS rebinding): a page on ``evil.example`` whose name is made to resolve to
  127.0.0.1 sends ``Host: evil.example``; only localhost, 127.0.0.1, [::1], the bound host and
  ``Settings.allowed_hosts`` are served (400 otherwise, also for websockets).
- **Cross-origin writes** (CSRF): a POST / DELETE whose ``Origin`` is not this server (nor one of
  ``Settings.cors_origins``), or without an Origin but with ``Sec-Fetch-Site`` other than
  same-origin / none, gets 403, with or without a token. A form or ``text/plain`` POST needs no
  CORS preflight, so without this any page the user opens could store or delete datasets.
  A client that is not a browser (curl, scripts) sends neither header and is not affected.
- **Body size**: a request other than an upload (POST /api/v1/datasets, which streams to disk
  under ``max_upload_bytes``) may carry at most ``MAX_BODY_BYTES``: FastAPI reads a JSON body
  into memory whole, so an endless chunked POST /filter would otherwise fill it (413).
- **Response headers**: ``X-Frame-Options: SAMEORIGIN`` and a Content-Security-Policy with
  ``frame-ancestors 'self'`` (only this server may frame its pages: the dashboard frames the 3D
  view), ``X-Content-Type-Options: nosniff`` and ``Referrer-Policy: no-referrer``.

A pure ASGI middleware: it neither buffers bodies nor wraps streaming responses.
"""

from __future__ import annotations

import json
from collections.abc import Awaitable, Callable, MutableMapping
from typing import Any
from urllib.parse import urlsplit

Scope = MutableMapping[str, Any]
Message = MutableMapping[str, Any]
Receive = Callable[[], Awaitable[Message]]
Send = Callable[[Message], Awaitable[None]]
ASGIApp = Callable[[Scope, Receive, Send], Awaitable[None]]

LOOPBACK_HOSTS = ("localhost", "127.0.0.1", "[::1]")
UPLOAD_PATH = "/api/v1/datasets"
MAX_BODY_BYTES = 1 << 20
"""Largest body of any request but an upload (JSON parameters are a few kB)."""
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
_WILDCARD_BINDS = ("0.0.0.0", "::", "[::]", "")

BASE_CSP = "frame-ancestors 'self'; object-src 'none'; base-uri 'self'; form-action 'self'"
DOCS_CSP = (
    "default-src 'self'; script-src 'self' 'unsafe-inline'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data:; " + BASE_CSP
)
"""The Swagger UI page (its assets are served from this server, its start script is inline)."""
PAGE_CSP = (
    "default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
    "img-src 'self' data: blob:; connect-src 'self'; worker-src 'self' blob:; "
    "frame-src 'self'; " + BASE_CSP
)
"""The dashboard page: its scripts and data from this server only (no inline script), so a
name or a warning that slipped into the page unescaped could not run."""
PAGE_CSPS = {"/": PAGE_CSP, "/docs": DOCS_CSP}


def host_name(host_header: str) -> str:
    """The host part of a ``Host`` header, lowercase, without the port (``[::1]`` kept) and
    without a trailing dot (``localhost.`` is localhost)."""
    host = host_header.strip().lower()
    if host.startswith("["):
        return host[: host.find("]") + 1] if "]" in host else host
    host = host.rsplit(":", 1)[0] if host.count(":") == 1 else host
    return host.removesuffix(".")


def allowed_hosts(bind_host: str | None, extra: tuple[str, ...]) -> frozenset[str] | None:
    """The host names served, or None when any is (``"*"`` in ``extra``)."""
    if "*" in extra:
        return None
    hosts = set(LOOPBACK_HOSTS) | {h.lower() for h in extra}
    if bind_host and bind_host not in _WILDCARD_BINDS:
        bound = bind_host.lower()
        hosts.add(f"[{bound}]" if ":" in bound and not bound.startswith("[") else bound)
    return frozenset(hosts)


def same_origin(origin: str, host_header: str) -> bool:
    """True when ``origin`` (scheme://host[:port]) names the host:port of ``host_header``."""
    if origin == "null":
        return False
    return urlsplit(origin).netloc.lower() == host_header.strip().lower()


def write_allowed(
    method: str,
    origin: str | None,
    fetch_site: str | None,
    host_header: str,
    cors_origins: tuple[str, ...],
) -> bool:
    """Whether a request may change state: safe methods always; else not from another site."""
    if method in SAFE_METHODS:
        return True
    if origin is not None:
        return origin in cors_origins or same_origin(origin, host_header)
    return fetch_site in (None, "same-origin", "none")


class GuardMiddleware:
    """The Host check, the cross-origin write refusal and the security headers (see the module
    docstring)."""

    def __init__(
        self,
        app: ASGIApp,
        bind_host: str | None = None,
        extra_hosts: tuple[str, ...] = (),
        cors_origins: tuple[str, ...] = (),
    ) -> None:
        self.app = app
        self.hosts = allowed_hosts(bind_host, extra_hosts)
        self.cors_origins = cors_origins

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers = _headers(scope)
        host = headers.get("host", "")
        # no Host at all (an HTTP/1.0 probe) cannot be a rebinding browser: served
        if self.hosts is not None and host and host_name(host) not in self.hosts:
            await _refuse(scope, send, 400, f"host {host[:80]!r} is not served here")
            return
        method = scope.get("method", "GET")
        if scope["type"] == "http" and not write_allowed(
            method, headers.get("origin"), headers.get("sec-fetch-site"), host, self.cors_origins
        ):
            await _refuse(scope, send, 403, "cross-origin request refused")
            return
        if scope["type"] == "websocket":
            await self.app(scope, receive, send)
            return
        if scope.get("path") != UPLOAD_PATH:  # the upload streams to disk under its own limit
            declared = headers.get("content-length", "")
            if declared.isdigit() and int(declared) > MAX_BODY_BYTES:
                await _refuse(scope, send, 413, f"request body over {MAX_BODY_BYTES} bytes")
                return
            receive = _capped(receive, MAX_BODY_BYTES)
        csp = PAGE_CSPS.get(scope.get("path", ""), BASE_CSP)

        async def send_with_headers(message: Message) -> None:
            if message["type"] == "http.response.start":
                message["headers"] = [*message.get("headers", []), *_security_headers(csp)]
            await send(message)

        await self.app(scope, receive, send_with_headers)


class BodyTooLarge(Exception):
    """A request body (other than an upload's) grew past ``MAX_BODY_BYTES``."""


def _capped(receive: Receive, limit: int) -> Receive:
    """``receive`` that raises BodyTooLarge once more than ``limit`` body bytes arrived (a
    chunked body declares no length)."""
    seen = 0

    async def capped() -> Message:
        nonlocal seen
        message = await receive()
        if message["type"] == "http.request":
            seen += len(message.get("body", b""))
            if seen > limit:
                raise BodyTooLarge(f"request body over {limit} bytes")
        return message

    return capped


def _headers(scope: Scope) -> dict[str, str]:
    """The request headers, lowercase names, latin-1 values (the first of repeated ones)."""
    out: dict[str, str] = {}
    for name, value in scope.get("headers", []):
        out.setdefault(name.decode("latin-1").lower(), value.decode("latin-1"))
    return out


def _security_headers(csp: str) -> list[tuple[bytes, bytes]]:
    return [
        (b"x-frame-options", b"SAMEORIGIN"),
        (b"content-security-policy", csp.encode()),
        (b"x-content-type-options", b"nosniff"),
        (b"referrer-policy", b"no-referrer"),
    ]


async def _refuse(scope: Scope, send: Send, status: int, detail: str) -> None:
    """Answer ``status`` with ``{"detail": ...}`` (http) or refuse the handshake (websocket)."""
    if scope["type"] == "websocket":
        await send({"type": "websocket.close", "code": 1008, "reason": detail[:120]})
        return
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [
                (b"content-type", b"application/json"),
                (b"content-length", str(len(body)).encode()),
                *_security_headers(BASE_CSP),
            ],
        }
    )
    await send({"type": "http.response.body", "body": body})
