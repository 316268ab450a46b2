"""The per-browser control lock: with a token set, each browser unlocks the controls itself.

Every browser sees the shared panel live. With ``PA10_SERVO_TOKEN`` set, a browser's
changes to the shared controls are refused (and put back in that browser) until it enters
the token in its own "Control lock" box; the box is per browser (viser's client-scoped
GUI), its text is checked with ``hmac.compare_digest`` (`server.view.guard.ViewAccess`),
cleared at once and never shown to anyone, logged or stored.

A locked browser also *sees* the shared controls disabled (greyed, not focusable): the
shared GUI reaches each browser through one broadcast stream, which is rewritten for a
locked browser only (`locked_window`: every shared input is created disabled there and no
update enables it; `server.view.guard.install_stream_filter`). On unlocking, that browser
is sent each control's real state (enabled where the panel enables it); on locking again,
every control disabled. Other browsers' streams are untouched. A slider's number box, which
viser 1.1 does not disable with its track, is made inert by the page style
`server.view.widgets.DISABLED_SLIDER_BOX_CSS`.
"""

from __future__ import annotations

import dataclasses
import logging
import threading
import time
from collections.abc import Sequence
from typing import Any

import viser

from server.view.guard import ViewAccess, install_stream_filter

__all__ = ["LOCKED_NOTE", "UNLOCKED_NOTE", "ControlLock", "locked_window"]

log = logging.getLogger(__name__)

LOCKED_NOTE = (
    "🔒 **Read-only in this browser.** The server has an API token: enter it to change "
    "runs from here. You see every change live meanwhile."
)
UNLOCKED_NOTE = "🔓 **Unlocked:** this browser may start, change and stop runs."
NOTIFY_EVERY_S = 3.0
"""Fewest seconds between two "read-only" notifications to one browser [s]."""


def locked_window(window: Sequence[Any]) -> Sequence[Any]:
    """A window of the shared GUI as a locked browser is shown it: every input disabled.

    A created input (its props have ``disabled``) comes disabled; an update that would
    enable one disables it instead. Changed messages are copies; the window itself is
    returned when nothing in it changes.
    """
    from viser import _messages

    out: list[Any] | None = None
    for k, message in enumerate(window):
        changed = None
        props = getattr(message, "props", None)
        if isinstance(message, _messages.GuiUpdateMessage):
            if message.updates.get("disabled") is False:
                updates = {**message.updates, "disabled": True}
                changed = dataclasses.replace(message, updates=updates)
        elif isinstance(props, _messages.GuiBaseProps) and not props.disabled:
            changed = dataclasses.replace(message, props=dataclasses.replace(props, disabled=True))
        if changed is not None:
            if out is None:
                out = list(window)
            out[k] = changed
    return window if out is None else out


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
            install_stream_filter(server, self._rewrite)
            server.on_client_connect(self._add_controls)

    def _rewrite(self, client_id: int, window: Sequence[Any]) -> Sequence[Any]:
        return locked_window(window) if self._access.locked(client_id) else window

    def _show_shared(self, client: viser.ClientHandle, *, locked: bool) -> None:
        """Send one browser every shared input's state: disabled (``locked``) or the real one."""
        handles = list(self._server.gui._gui_input_handle_from_uuid.values())
        connection = client._websock_connection
        for handle in handles:
            if handle._impl.removed:
                continue
            disabled = True if locked else bool(handle.disabled)
            message = self._update_message(handle._impl.uuid, {"disabled": disabled})
            connection.queue_message(message)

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
                self._show_shared(client, locked=False)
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
            self._show_shared(client, locked=True)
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
