"""The REST server's front door: Host allow-list, request framing, and request time limits.

* `RequestGuard` (ASGI middleware, outermost): 400 for a ``Host`` not on the allow-list
  (DNS rebinding, see `server.hosts`) and for a request that has both ``Content-Length``
  and ``Transfer-Encoding`` (request smuggling through a proxy that reads the other one);
  403 for a state-changing request (not GET/HEAD/OPTIONS) from a browser page of another
  origin (its ``Origin`` is neither this server's nor in ``PA10_SERVO_CORS_ORIGINS``): a
  page could otherwise send a JSON body without a Content-Type and start runs (CSRF).
* `guarded_h11` (uvicorn protocol): a client must send a whole request (headers and body)
  within ``header_timeout_s`` of starting it; uvicorn itself only times out idle
  keep-alive connections, so a client sending a byte now and then (slowloris) would
  otherwise hold its connection forever.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from typing import Any
from urllib.parse import urlsplit

import h11
from starlette.types import ASGIApp, Receive, Scope, Send
from uvicorn.protocols.http.h11_impl import H11Protocol

from server.hosts import HostAllowList

__all__ = ["RequestGuard", "guarded_h11"]


class RequestGuard:
    """Refuse a foreign ``Host`` and ambiguous framing with a JSON 400 (and close).

    Args:
        app: the ASGI app.
        hosts: the names this server answers.
    """

    def __init__(self, app: ASGIApp, hosts: HostAllowList, origins: Sequence[str] = ()) -> None:
        self.app = app
        self.hosts = hosts
        self.origins = frozenset(o.strip().rstrip("/").lower() for o in origins)

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        headers: list[tuple[bytes, bytes]] = scope.get("headers", [])
        hosts = [v for k, v in headers if k == b"host"]
        problem = None
        if len(hosts) != 1 or not self.hosts.allows(hosts[0].decode("latin-1")):
            problem = (
                "Host header not served here: use the server's own address "
                "(localhost, 127.0.0.1, [::1] or PA10_SERVO_ALLOWED_HOSTS; docs/SECURITY.md)"
            )
        elif any(k == b"transfer-encoding" for k, _ in headers) and any(
            k == b"content-length" for k, _ in headers
        ):
            problem = "a request may not have both Content-Length and Transfer-Encoding"
        elif scope.get("method", "GET") not in _SAFE and not self._origin_ok(headers, hosts[0]):
            problem = "a change from a page of another origin is refused (docs/SECURITY.md)"
        if problem is None:
            await self.app(scope, receive, send)
            return
        code = 400 if "another origin" not in problem else 403
        if scope["type"] == "websocket":
            await send({"type": "websocket.close", "code": 1008})
            return
        body = json.dumps({"detail": problem}).encode()
        await send(
            {
                "type": "http.response.start",
                "status": code,
                "headers": [
                    (b"content-type", b"application/json"),
                    (b"content-length", str(len(body)).encode()),
                    (b"connection", b"close"),
                ],
            }
        )
        await send({"type": "http.response.body", "body": body})

    def _origin_ok(self, headers: list[tuple[bytes, bytes]], host: bytes) -> bool:
        """No Origin (not a browser page), the server's own, or an allowed one."""
        origins = [v for k, v in headers if k == b"origin"]
        if not origins:
            return True
        origin = origins[0].decode("latin-1").strip().rstrip("/").lower()
        if len(origins) > 1 or origin == "null":
            return False
        if origin in self.origins:
            return True
        parts = urlsplit(origin)
        own = host.decode("latin-1").strip().lower()
        return parts.scheme in ("http", "https") and parts.netloc == own


_SAFE = frozenset({"GET", "HEAD", "OPTIONS"})


def guarded_h11(header_timeout_s: float) -> type[H11Protocol]:
    """uvicorn's h11 protocol with a deadline for each request to arrive whole [s]."""

    class GuardedH11Protocol(H11Protocol):
        """Closes a connection whose request has not fully arrived ``header_timeout_s``
        after the connection opened or the previous response ended."""

        _deadline_task: Any = None

        def connection_made(self, transport: Any) -> None:
            super().connection_made(transport)
            self._arm()

        def _arm(self) -> None:
            self._disarm()
            self._deadline_task = self.loop.call_later(header_timeout_s, self._too_slow)

        def _disarm(self) -> None:
            if self._deadline_task is not None:
                self._deadline_task.cancel()
                self._deadline_task = None

        def _too_slow(self) -> None:
            self._deadline_task = None
            if self.transport.is_closing():
                return
            if self.conn.their_state in (h11.IDLE, h11.SEND_BODY):  # request incomplete
                self.transport.close()

        def data_received(self, data: bytes) -> None:
            super().data_received(data)
            if self.conn.their_state not in (h11.IDLE, h11.SEND_BODY):
                self._disarm()  # the whole request is in: the app takes its time

        def on_response_complete(self) -> None:
            super().on_response_complete()
            if not self.transport.is_closing():
                self._arm()

        def connection_lost(self, exc: Exception | None) -> None:
            self._disarm()
            super().connection_lost(exc)

    return GuardedH11Protocol
