"""What a browser may do to the live view: the websocket handshake and every message it sends.

viser (1.x) has no authentication and trusts its clients: it accepts a websocket from any
web page (any ``Origin``), answers any ``Host`` (DNS rebinding), and applies every property
a ``GuiUpdateMessage`` names, callbacks included. This module closes that from outside,
through two hooks, both checked against the installed viser before the view starts:

* the opening handshake: viser passes its HTTP handler to ``websockets.asyncio.server.serve``
  as ``process_request``; while viser starts, `guarded_serve` wraps that call so that our
  `HandshakeGate` runs first. It refuses a foreign ``Host`` (400) and a websocket whose
  ``Origin`` is not the page's own (or a configured one) (403), before any viser code runs.
* incoming messages: viser dispatches each decoded client message through
  ``WebsockServer._handle_incoming_message`` (and the same method of the client's
  connection); `install_message_filter` puts `MessageFilter.admit` in front of both. Only
  the viewer camera and GUI value updates pass. A GUI update passes only if it changes
  nothing but ``value`` of a known, enabled, visible control, with a value of the control's
  type (a dropdown's option, a finite number within a number field's range, a short text).
  With a token set, a browser changes the shared controls only after it unlocked them with
  the token (`ViewAccess`); until then they are read-only for it and a refused change is
  put back in that browser.
* outgoing messages: every browser reads the shared (server-scoped) GUI from one broadcast
  buffer through ``AsyncMessageBuffer.window_generator``; `install_stream_filter` lets each
  window be rewritten for one browser before it is sent (`server.view.lock` shows a locked
  browser its shared controls disabled). Nothing in the buffer is changed: a rewritten
  message is a copy.

Controls still act only through the run manager (``server.view.gui``), the path of the
REST API, so every change is validated there as well. See docs/SECURITY.md.
"""

from __future__ import annotations

import contextlib
import hmac
import inspect
import logging
import math
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from typing import Any
from urllib.parse import urlsplit

import viser
from websockets.datastructures import Headers
from websockets.http11 import Request, Response

from server.hosts import HostAllowList, host_name

__all__ = [
    "MAX_MESSAGE_BYTES",
    "MAX_TEXT_CHARS",
    "MAX_VIEW_CONNECTIONS",
    "GuardUnavailable",
    "HandshakeGate",
    "MessageFilter",
    "ViewAccess",
    "check_server",
    "check_viser",
    "guarded_serve",
    "install_message_filter",
    "install_stream_filter",
]

log = logging.getLogger(__name__)

SUPPORTED_VISER_MAJOR = 1
"""viser major version whose internals the hooks were written against (and tested on)."""
MAX_MESSAGE_BYTES = 256 * 1024
"""Largest websocket message a browser may send [bytes] (viser's default is 50 MB)."""
MAX_VIEW_CONNECTIONS = 64
"""Connections the view's port holds at once (browsers, and requests being answered); a
websocket beyond them is refused with 503. Each browser costs the view some 0.7 MB and a
share of its thread, and any local process can open websockets."""
MAX_TEXT_CHARS = 200
"""Longest text a browser may put into a text box [characters]."""
MAX_UNLOCK_FAILURES = 5
"""Wrong tokens a browser may try before it must wait `UNLOCK_BACKOFF_S`."""
UNLOCK_BACKOFF_S = 30.0
"""How long a browser that tried too many wrong tokens waits [s]."""


class GuardUnavailable(RuntimeError):  # noqa: N818 - reads as the condition
    """The installed viser does not have the internals the guard hooks (never run unguarded)."""


def check_viser() -> None:
    """Raise GuardUnavailable unless viser is 1.x with the hooked methods and messages."""
    from viser import _messages, infra

    version = str(getattr(viser, "__version__", "0"))
    try:
        major = int(version.split(".")[0])
    except ValueError:
        major = -1
    missing = [
        name
        for obj, name in (
            (infra.WebsockServer, "_handle_incoming_message"),
            (infra.WebsockClientConnection, "_handle_incoming_message"),
            (_messages, "GuiUpdateMessage"),
            (_messages, "ViewerCameraMessage"),
        )
        if not hasattr(obj, name)
    ]
    if major != SUPPORTED_VISER_MAJOR or missing:
        raise GuardUnavailable(
            f"viser {version}: the live view's guard supports viser {SUPPORTED_VISER_MAJOR}.x"
            + (f" (missing {', '.join(missing)})" if missing else "")
            + "; the view does not start without it"
        )


def check_server(server: viser.ViserServer) -> None:
    """Raise GuardUnavailable unless a started server has the per-instance state hooked."""
    ws = getattr(server, "_websock_server", None)
    missing = [
        name
        for obj, name in (
            (server, "_websock_server"),
            (ws, "_client_connect_cb"),
            (ws, "_broadcast_buffer"),
            (getattr(ws, "_broadcast_buffer", None), "window_generator"),
            (server.gui, "_gui_input_handle_from_uuid"),
        )
        if obj is None or not hasattr(obj, name)
    ]
    if missing or not isinstance(getattr(ws, "_client_connect_cb", None), list):
        raise GuardUnavailable(
            f"viser {viser.__version__}: missing {', '.join(missing) or '_client_connect_cb'}"
            "; the view does not start without its guard"
        )


# --- the opening handshake -----------------------------------------------------------


def _plain(status: int, reason: str, text: str) -> Response:
    body = text.encode()
    headers = Headers(
        [
            ("Content-Type", "text/plain; charset=utf-8"),
            ("Content-Length", str(len(body))),
            ("Connection", "close"),
        ]
    )
    return Response(status, reason, headers, body)


class HandshakeGate:
    """Decides on each HTTP request to the view's port before viser sees it.

    Args:
        hosts: the ``Host`` names answered (loopback, the bind address, configured ones).
        origins: extra websocket ``Origin`` values allowed (``scheme://host[:port]``),
            besides the page's own (same scheme-less host and port as ``Host``).
        max_connections: a websocket is refused (503) while the port holds this many
            connections, the one asking included.
    """

    def __init__(
        self,
        hosts: HostAllowList,
        origins: Sequence[str] = (),
        max_connections: int = MAX_VIEW_CONNECTIONS,
    ) -> None:
        self.hosts = hosts
        self.max_connections = max_connections
        self.origins = frozenset(o.strip().rstrip("/").lower() for o in origins if o.strip())
        self.accepting = False
        """False until the view is set up (its message filter in place): websockets get 503."""

    def origin_allowed(self, origin: str | None, host: str) -> bool:
        """Whether a websocket from a page of ``origin`` may connect (``host``: its Host)."""
        if origin is None:
            return False
        text = origin.strip().rstrip("/").lower()
        if text in self.origins:
            return True
        parts = urlsplit(text)
        if parts.scheme not in ("http", "https") or not parts.netloc:
            return False
        return parts.netloc == host.strip().lower()

    def check(self, request: Request, connections: int = 1) -> Response | None:
        """A refusal for ``request``, or None to let viser answer it (``connections``: how
        many the port holds, this one included)."""
        hosts = request.headers.get_all("Host")
        if len(hosts) != 1 or not self.hosts.allows(hosts[0]):
            name = host_name(hosts[0]) if len(hosts) == 1 else None
            log.warning("live view: refused a request for host %r", (name or "?")[:64])
            return _plain(400, "Bad Request", "Host not served here (see docs/SECURITY.md)\n")
        if request.headers.get("Upgrade", "").lower() == "websocket":
            origins = request.headers.get_all("Origin")
            origin = origins[0] if len(origins) == 1 else None
            if not self.origin_allowed(origin, hosts[0]):
                log.warning("live view: refused a websocket from origin %r", (origin or "")[:64])
                return _plain(403, "Forbidden", "websocket origin not allowed\n")
            if not self.accepting:
                return _plain(503, "Service Unavailable", "the live view is starting\n")
            if connections > self.max_connections:
                log.warning("live view: refused a websocket: %d connections open", connections)
                return _plain(
                    503,
                    "Service Unavailable",
                    f"the live view serves at most {self.max_connections} connections\n",
                )
        return None


_serve_lock = threading.Lock()


@contextlib.contextmanager
def guarded_serve(gate: HandshakeGate) -> Iterator[Callable[[], int]]:
    """While the block runs, ``websockets.asyncio.server.serve`` puts ``gate`` first.

    Used around ``viser.ViserServer(...)``, which starts listening before it returns. The
    context yields a function telling how many servers were wrapped (0 means viser did not
    start through this hook: the caller must then refuse to serve). Incoming messages are
    also limited to `MAX_MESSAGE_BYTES`.
    """
    import websockets.asyncio.server as ws_server

    original = ws_server.serve
    wrapped = 0

    def serve(*args: Any, **kwargs: Any) -> Any:
        nonlocal wrapped
        inner = kwargs.get("process_request")

        async def process_request(connection: Any, request: Request) -> Response | None:
            # every connection of the port, from its accept on (handshakes under way too)
            handlers = getattr(getattr(connection, "server", None), "handlers", None)
            refused = gate.check(request, len(handlers) if handlers is not None else 1)
            if refused is not None:
                return refused
            if inner is None:
                return None
            result = inner(connection, request)
            if inspect.isawaitable(result):
                result = await result
            return result

        kwargs["process_request"] = process_request
        kwargs["max_size"] = MAX_MESSAGE_BYTES
        wrapped += 1
        return original(*args, **kwargs)

    with _serve_lock:
        ws_server.serve = serve  # type: ignore[assignment,misc]
        try:
            yield lambda: wrapped
        finally:
            ws_server.serve = original  # type: ignore[misc]


# --- who may change the controls ---------------------------------------------------------


class ViewAccess:
    """Which browsers may change the shared controls.

    Without a token every browser that passed the handshake may. With one, a browser
    (client id) may only after `try_unlock` with the token; the token is compared with
    ``hmac.compare_digest`` and never stored per client, echoed or logged.

    Args:
        token: the server's API token (``PA10_SERVO_TOKEN``), or None.
    """

    def __init__(self, token: str | None) -> None:
        self._token = token.encode() if token else None
        self._lock = threading.Lock()
        self._unlocked: set[int] = set()
        self._failures: dict[int, tuple[int, float]] = {}

    @property
    def token_set(self) -> bool:
        """Whether the controls need unlocking."""
        return self._token is not None

    def locked(self, client_id: int) -> bool:
        """Whether this browser may not change the shared controls now."""
        if self._token is None:
            return False
        with self._lock:
            return client_id not in self._unlocked

    def try_unlock(self, client_id: int, text: str, now: float | None = None) -> str:
        """Compare ``text`` with the token: ``"unlocked"``, ``"wrong"`` or ``"wait"``.

        After `MAX_UNLOCK_FAILURES` wrong tokens the browser must wait `UNLOCK_BACKOFF_S`.
        """
        if self._token is None:
            return "unlocked"
        now = time.monotonic() if now is None else now
        with self._lock:
            count, since = self._failures.get(client_id, (0, now))
            if count >= MAX_UNLOCK_FAILURES and now - since < UNLOCK_BACKOFF_S:
                return "wait"
            if count >= MAX_UNLOCK_FAILURES:
                count = 0
        ok = hmac.compare_digest(text.strip().encode(), self._token)
        with self._lock:
            if ok:
                self._unlocked.add(client_id)
                self._failures.pop(client_id, None)
                return "unlocked"
            self._failures[client_id] = (count + 1, now)
        log.warning("live view: client %d gave a wrong token", client_id)
        return "wrong"

    def lock(self, client_id: int) -> None:
        """Make the controls read-only for this browser again."""
        with self._lock:
            self._unlocked.discard(client_id)

    def forget(self, client_id: int) -> None:
        """The browser disconnected."""
        with self._lock:
            self._unlocked.discard(client_id)
            self._failures.pop(client_id, None)


# --- incoming messages ------------------------------------------------------------------


def _is_number(value: Any) -> bool:
    return (
        isinstance(value, int | float)
        and not isinstance(value, bool)
        and math.isfinite(float(value))
    )


def value_problem(handle: Any, value: Any) -> str | None:
    """Why ``value`` is not one the control ``handle`` can hold, or None."""
    if isinstance(handle, viser.GuiButtonHandle | viser.GuiCheckboxHandle):
        return None if isinstance(value, bool) else "not a boolean"
    if isinstance(handle, viser.GuiDropdownHandle):
        return None if isinstance(value, str) and value in handle.options else "not an option"
    if isinstance(handle, viser.GuiTextHandle):
        if not isinstance(value, str):
            return "not a text"
        return None if len(value) <= MAX_TEXT_CHARS else "text too long"
    if isinstance(handle, viser.GuiSliderHandle):
        # the slider's own box takes typed numbers beyond its ends: the panel refuses them
        return None if _is_number(value) else "not a finite number"
    if isinstance(handle, viser.GuiNumberHandle):
        if not _is_number(value):
            return "not a finite number"
        lo, hi = handle.min, handle.max
        if (lo is not None and value < lo) or (hi is not None and value > hi):
            return "out of the field's range"
        return None
    return "not a control the view offers"


RefusedCallback = Callable[[int, Any, str], None]
"""``on_refused(client_id, handle or None, why)``: a GUI update was dropped."""


class MessageFilter:
    """Admits or drops each decoded client message before viser dispatches it.

    Args:
        server: the viser server (its GUI's controls are the shared ones).
        access: who may change the shared controls.
        on_refused: told of each dropped GUI update (to put the value back, notify).
    """

    def __init__(
        self,
        server: viser.ViserServer,
        access: ViewAccess,
        on_refused: RefusedCallback | None = None,
    ) -> None:
        from viser import _messages

        self._server = server
        self._access = access
        self._on_refused = on_refused
        self._camera = _messages.ViewerCameraMessage
        self._update = _messages.GuiUpdateMessage
        self.dropped = 0
        """Messages dropped so far (for tests and logs)."""

    def _client_handles(self, client_id: int) -> dict[str, Any]:
        client = self._server.get_clients().get(client_id)
        if client is None:
            return {}
        handles: dict[str, Any] = client.gui._gui_input_handle_from_uuid
        return handles

    def admit(self, client_id: int, message: Any, scope: str) -> bool:
        """Whether viser may dispatch ``message`` to ``scope`` (``"server"`` | ``"client"``)."""
        if isinstance(message, self._camera):
            return True
        if not isinstance(message, self._update):
            if scope != "server":  # both scopes see every message: report it once
                return False
            return self._drop(client_id, None, f"{type(message).__name__} is not accepted", scope)
        shared: dict[str, Any] = self._server.gui._gui_input_handle_from_uuid
        handles = shared if scope == "server" else self._client_handles(client_id)
        handle = handles.get(message.uuid)
        if handle is None:
            return False  # another scope's control (or none): that scope decides
        updates = message.updates
        if not isinstance(updates, dict) or set(updates) != {"value"}:
            names = ", ".join(sorted(map(str, updates)))[:80] if isinstance(updates, dict) else ""
            return self._drop(client_id, handle, f"may change only 'value', not {names}", scope)
        if handle._impl.removed or handle.disabled or not handle.visible:
            return self._drop(client_id, handle, "the control is disabled", scope)
        problem = value_problem(handle, updates["value"])
        if problem is not None:
            return self._drop(client_id, handle, problem, scope)
        if scope == "server" and self._access.locked(client_id):
            return self._drop(client_id, handle, "locked", scope, quiet=True)
        return True

    def _drop(
        self, client_id: int, handle: Any, why: str, scope: str, *, quiet: bool = False
    ) -> bool:
        self.dropped += 1
        if not quiet:
            log.warning("live view: dropped a message from client %d: %s", client_id, why)
        if self._on_refused is not None and (handle is not None or scope == "server"):
            try:
                self._on_refused(client_id, handle, why)
            except Exception:
                log.exception("live view: reporting a refused message failed")
        return False


def install_message_filter(server: viser.ViserServer, message_filter: MessageFilter) -> None:
    """Put ``message_filter`` in front of viser's dispatch of every client message."""
    ws = server._websock_server
    dispatch = ws._handle_incoming_message

    async def server_scope(client_id: Any, message: Any) -> None:
        if message_filter.admit(int(client_id), message, "server"):
            await dispatch(client_id, message)

    ws._handle_incoming_message = server_scope  # type: ignore[method-assign]

    def wrap_connection(connection: Any) -> None:
        own = connection._handle_incoming_message

        async def client_scope(client_id: Any, message: Any) -> None:
            if message_filter.admit(int(client_id), message, "client"):
                await own(client_id, message)

        connection._handle_incoming_message = client_scope

    # first of the connect callbacks: before any message of the new client is read
    ws._client_connect_cb.insert(0, wrap_connection)


StreamFilter = Callable[[int, Sequence[Any]], Sequence[Any]]
"""``rewrite(client_id, window) -> window``: what one browser is sent of a broadcast window."""


def install_stream_filter(server: viser.ViserServer, rewrite: StreamFilter) -> None:
    """Pass every window of the shared broadcast buffer through ``rewrite`` per browser.

    Each browser's sender takes its windows from ``window_generator(client_id)`` of the
    broadcast buffer (its backlog on connecting, then every new window); the generator
    is wrapped so that ``rewrite`` sees each window, in order, just before it is sent.
    ``rewrite`` must not change the messages it is given (they are every browser's): it
    returns copies of those it changes.
    """
    buffer = server._websock_server._broadcast_buffer
    original = buffer.window_generator

    def window_generator(client_id: int, *args: Any, **kwargs: Any) -> Any:
        inner = original(client_id, *args, **kwargs)

        async def rewritten() -> Any:
            try:
                async for window in inner:
                    try:
                        out = rewrite(int(client_id), window)
                    except Exception:  # never lose a window over a rewrite
                        log.exception("live view: rewriting a window failed")
                        out = window
                    yield out
            finally:
                await inner.aclose()

        return rewritten()

    buffer.window_generator = window_generator  # type: ignore[method-assign]
