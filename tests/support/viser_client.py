"""A raw websocket client of the live view: what a hostile page or script can send viser."""

from __future__ import annotations

import contextlib
import socket
import threading
import time
from typing import Any

import msgspec
import viser
from websockets.exceptions import ConnectionClosed, InvalidStatus
from websockets.sync.client import ClientConnection, connect

__all__ = ["InvalidStatus", "RawViserClient", "handshake_status", "watcher"]

SUBPROTOCOL = f"viser-v{viser.__version__}"
HANDSHAKE_TIMEOUT_S = 90.0
"""Safety bound of a websocket handshake with the view's server thread: only a hang reaches
it (a busy machine answers late)."""


def handshake_status(port: int, origin: str | None, host: str | None = None) -> int:
    """The HTTP status of a websocket handshake (101 when it is accepted).

    ``host`` is the ``Host`` header sent (default ``127.0.0.1:<port>``); the connection
    always goes to 127.0.0.1, as after a DNS rebinding.
    """
    sock = socket.create_connection(("127.0.0.1", port), timeout=HANDSHAKE_TIMEOUT_S)
    try:
        with connect(
            f"ws://{host or f'127.0.0.1:{port}'}",
            sock=sock,
            origin=origin,  # type: ignore[arg-type]
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            open_timeout=HANDSHAKE_TIMEOUT_S,
        ):
            return 101
    except InvalidStatus as exc:
        return int(exc.response.status_code)
    finally:
        sock.close()


class RawViserClient:
    """A connected client that sends hand-made viser messages (and drains what it gets)."""

    def __init__(self, port: int, origin: str | None = None) -> None:
        self.ws: ClientConnection = connect(
            f"ws://127.0.0.1:{port}",
            origin=origin or f"http://127.0.0.1:{port}",  # type: ignore[arg-type]
            subprotocols=[SUBPROTOCOL],  # type: ignore[list-item]
            open_timeout=HANDSHAKE_TIMEOUT_S,
        )
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()

    def _drain(self) -> None:
        with contextlib.suppress(ConnectionClosed, OSError):
            while True:
                self.ws.recv()

    def send(self, message_type: str, **fields: Any) -> None:
        """Send one message as viser's client encodes it (msgpack with a ``type``)."""
        self.ws.send(msgspec.msgpack.encode({"type": message_type, **fields}))

    def hello(self) -> None:
        """The first camera message, after which viser counts the client as connected."""
        self.send(
            "ViewerCameraMessage",
            wxyz=[1.0, 0.0, 0.0, 0.0],
            position=[0.0, -2.0, 1.0],
            fov=1.0,
            near=0.01,
            far=100.0,
            image_height=480,
            image_width=640,
            look_at=[0.0, 0.0, 0.5],
            up_direction=[0.0, 0.0, 1.0],
        )

    def update(self, handle: Any, **updates: Any) -> None:
        """A GuiUpdateMessage for a control (``value=…`` or anything else)."""
        self.send("GuiUpdateMessage", uuid=handle._impl.uuid, updates=updates)

    def close(self) -> None:
        self.ws.close()
        self._reader.join(5.0)


def watcher(server: viser.ViserServer, timeout_s: float = 120.0) -> RawViserClient:
    """A client counted as connected by ``server`` (the live view draws only for those).

    Returns once ``server.get_clients()`` holds it; close it when done.
    """
    before = set(server.get_clients())
    client = RawViserClient(server.get_port())
    client.hello()
    deadline = time.monotonic() + timeout_s
    while not set(server.get_clients()) - before:
        if time.monotonic() > deadline:
            client.close()
            raise AssertionError("the watching client was not counted as connected")
        time.sleep(0.02)
    return client
