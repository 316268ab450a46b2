"""A locked browser is shown the shared controls disabled: the rewrite of its broadcast stream."""

from __future__ import annotations

from typing import Any

import pytest

from server.view.lock import locked_window

viser = pytest.importorskip("viser")


def broadcast(server: Any) -> list[Any]:
    """Every message of the shared broadcast buffer, in order."""
    buffer = server._websock_server._broadcast_buffer
    return [buffer.message_from_id[k] for k in sorted(buffer.message_from_id)]


def test_inputs_are_created_disabled_and_nothing_else_changes(server: Any) -> None:
    from viser import _messages

    server.gui.add_button("Start")
    server.gui.add_slider("K", min=0.0, max=1.0, step=0.1, initial_value=0.5)
    server.gui.add_text("α", "0")
    server.gui.add_markdown("note")
    window = broadcast(server)
    shown = locked_window(window)
    inputs = [m for m in shown if isinstance(getattr(m, "props", None), _messages.GuiBaseProps)]
    assert len(inputs) == 3 and all(m.props.disabled for m in inputs)
    originals = [m for m in window if isinstance(getattr(m, "props", None), _messages.GuiBaseProps)]
    assert not any(m.props.disabled for m in originals)  # the buffer's messages are untouched
    others = [m for m in shown if m not in inputs]
    assert all(any(m is o for o in window) for m in others)  # the rest passes as it is


def test_an_update_never_enables_a_control_in_a_locked_browser(server: Any) -> None:
    from viser import _messages

    enable = _messages.GuiUpdateMessage("u1", {"disabled": False})
    value = _messages.GuiUpdateMessage("u2", {"value": 0.3})
    disable = _messages.GuiUpdateMessage("u3", {"disabled": True})
    window = [enable, value, disable]
    shown = locked_window(window)
    assert shown[0].updates == {"disabled": True} and enable.updates == {"disabled": False}
    assert shown[1] is value and shown[2] is disable
    assert locked_window([value]) == [value]
