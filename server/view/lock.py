"""The per-browser control lock: with a token set, each browser unlocks the controls itself.

Every browser sees the shared panel live. With ``PA10_SERVO_TOKEN`` set, a browser's
changes to the shared controls are refused (and put back in that browser) until it enters
the token in its own "Control lock" box; the box is per browser (viser's client-scoped
GUI), its text is checked with ``hmac.compare_digest`` (`server.view.guard.ViewAccess`),
cleared at once and never shown to anyone, logged or stored.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

import viser

from server.view.guard import ViewAccess

__all__ = ["LOCKED_NOTE", "UNLOCKED_NOTE", "ControlLock"]

log = logging.getLogger(__name__)

LOCKED_NOTE = (
    "🔒 **Read-only in this browser.** The server has an API token: enter it to change "
    "runs from here. You see every change live meanwhile."
)
UNLOCKED_NOTE = "🔓 **Unlocked:** this browser may start, change and stop runs."
NOTIFY_EVERY_S = 3.0
"""Fewest seconds between two "read-only" notifications to one browser [s]."""


class ControlLock:
    """Adds the lock box to each browser (when a token is set); handles refused changes.

    Args:
        server: the viser server.
        access: who may change the shared controls.
    """

    def __init__(self, server: viser.ViserServer, access: ViewAccess) -> None:
        from viser import _messages

        self._server = server
        self._access = access
        self._update_message = _messages.GuiUpdateMessage
        self._lock = threading.Lock()
        self._notified: dict[int, float] = {}
        self.notes: dict[int, viser.GuiMarkdownHandle] = {}
        """Each browser's lock note (client id → handle), while it is connected."""
        self.controls: dict[int, tuple[Any, Any, Any]] = {}
        """Each browser's (token box, unlock button, lock button), while it is connected."""
        server.on_client_disconnect(self._gone)
        if access.token_set:
            server.on_client_connect(self._add_controls)

    def _add_controls(self, client: viser.ClientHandle) -> None:
        gui, cid = client.gui, client.client_id
        with gui.add_folder("Control lock", order=-1000.0):
            note = gui.add_markdown(LOCKED_NOTE)
            box = gui.add_text(
                "API token",
                "",
                hint="The server's PA10_SERVO_TOKEN. Checked on the server, then cleared; "
                "never shown to other browsers, logged or stored.",
            )
            unlock = gui.add_button("Unlock controls", hint="Check the token typed above")
            relock = gui.add_button("Lock again", visible=False, hint="Back to read-only")
        with self._lock:
            self.notes[cid] = note
            self.controls[cid] = (box, unlock, relock)

        def on_unlock(_: viser.GuiEvent[Any]) -> None:
            text = str(box.value)
            box.value = ""  # type: ignore[misc]  # never left in the box
            result = self._access.try_unlock(cid, text)
            if result == "unlocked":
                note.content = UNLOCKED_NOTE
                unlock.visible = box.visible = False
                relock.visible = True
                return
            note.content = (
                LOCKED_NOTE + "\n\n⚠ Wrong token."
                if result == "wrong"
                else LOCKED_NOTE + "\n\n⚠ Too many wrong tokens: wait half a minute."
            )

        def on_relock(_: viser.GuiEvent[Any]) -> None:
            self._access.lock(cid)
            note.content = LOCKED_NOTE
            unlock.visible = box.visible = True
            relock.visible = False

        unlock.on_click(on_unlock)
        relock.on_click(on_relock)

    def _gone(self, client: viser.ClientHandle) -> None:
        self._access.forget(client.client_id)
        with self._lock:
            self.notes.pop(client.client_id, None)
            self.controls.pop(client.client_id, None)
            self._notified.pop(client.client_id, None)

    def refused(self, client_id: int, handle: Any, why: str) -> None:
        """A change from this browser was dropped: show it its old value again; tell it why."""
        client = self._server.get_clients().get(client_id)
        if client is None:
            return
        if handle is not None and not handle._impl.removed:
            message = self._update_message(handle._impl.uuid, {"value": handle.value})
            client._websock_connection.queue_message(message)
        now = time.monotonic()
        with self._lock:
            if now - self._notified.get(client_id, -NOTIFY_EVERY_S) < NOTIFY_EVERY_S:
                return
            self._notified[client_id] = now
        if why == "locked":
            title, body = "Read-only", "Enter the API token under Control lock to change runs."
        else:
            title, body = "Change refused", "That control cannot take this change."
        try:
            client.add_notification(title, body, auto_close_seconds=4.0)
        except Exception:  # a browser that just left
            log.debug("live view: could not notify client %d", client_id, exc_info=True)
