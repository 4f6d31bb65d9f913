"""How ``imulab serve`` runs uvicorn: connection limits, timeouts, and the exposure warning.

uvicorn (h11) has a keep-alive timeout but none for a request's headers: a client that opens a
connection and sends half a header block keeps it (and a file descriptor) forever. The protocol
here closes a connection that has not sent complete request headers within
``Settings.header_timeout_s`` of connecting or of its previous response. Bodies have their own
deadline in :func:`imulab.api.upload.receive_to_file`; ``limit_concurrency`` answers 503 past
``Settings.max_connections``, and the soft open-file limit is raised to the hard one.
"""

from __future__ import annotations

import asyncio
import logging
import resource
from typing import Any

from uvicorn.protocols.http.h11_impl import H11Protocol

from imulab.api.guard import LOOPBACK_HOSTS
from imulab.service.settings import Settings

log = logging.getLogger("imulab.serve")


def header_timeout_protocol(timeout_s: float) -> type[H11Protocol]:
    """uvicorn's h11 protocol with a deadline of ``timeout_s`` s for each request's headers."""

    class HeaderTimeoutProtocol(H11Protocol):
        _header_timer: asyncio.TimerHandle | None = None

        def connection_made(self, transport: asyncio.Transport) -> None:  # type: ignore[override]
            super().connection_made(transport)
            self._arm()

        def on_response_complete(self) -> None:
            super().on_response_complete()
            self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

        def handle_websocket_upgrade(self, event: Any) -> None:
            self._disarm()  # the websocket protocol owns the connection from here on
            super().handle_websocket_upgrade(event)

        def _disarm(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
                self._header_timer = None

        def _arm(self) -> None:
            if self._header_timer is not None:
                self._header_timer.cancel()
            self._header_timer = self.loop.call_later(timeout_s, self._expire)

        def _expire(self) -> None:
            # a request in progress (headers complete) is the body deadline's business
            waiting = self.cycle is None or self.cycle.response_complete
            mine = self.transport.get_protocol() is self  # not upgraded to a websocket
            if waiting and mine and not self.transport.is_closing():
                self.transport.close()

    return HeaderTimeoutProtocol


def raise_open_files_limit() -> int:
    """Raise the soft limit of open files to the hard one; returns the new soft limit."""
    soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
    if hard != resource.RLIM_INFINITY and soft < hard:
        try:
            resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
            soft = hard
        except (ValueError, OSError):
            pass
    return soft


def uvicorn_options(settings: Settings) -> dict[str, Any]:
    """Keyword arguments for ``uvicorn.run`` / ``uvicorn.Config`` that apply the settings'
    connection limits and timeouts."""
    return {
        "http": header_timeout_protocol(settings.header_timeout_s),
        "limit_concurrency": settings.max_connections,
        "timeout_keep_alive": 5,
        "h11_max_incomplete_event_size": 64 * 1024,
    }


def exposure_warning(host: str, token: str | None) -> str | None:
    """The warning to print when ``host`` is not loopback and no token is set, else None."""
    if token or host.lower() in (*LOOPBACK_HOSTS, "::1") or host.startswith("127."):
        return None
    return (
        f"WARNING: imulab is serving on {host} with no access token: anyone who can reach this "
        "machine can read, upload and delete datasets. Set IMULAB_TOKEN (and IMULAB_ALLOWED_HOSTS "
        "with the host names clients use), or bind 127.0.0.1."
    )
