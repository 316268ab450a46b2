"""Attacks on a real viser live view: foreign origins and hosts, forged GUI messages, the lock.

Each test starts the view on a free port and talks to it with a raw websocket client
(`tests.support.viser_client`), as a hostile page or a local script could.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import httpx
import pytest

from server.view import LiveView, ViewSettings, create_live_view
from server.view.lock import UNLOCKED_NOTE
from tests.support.live_server import wait_for
from tests.support.view_fakes import FakeManager
from tests.support.viser_client import RawViserClient, handshake_status

TOKEN = "s3cret-token-for-tests"


TIMEOUT_S = 15.0
"""The safety timeout of the waits: only a hang reaches it, never a busy machine."""


@pytest.fixture
def manager() -> Iterator[FakeManager]:
    m = FakeManager()
    yield m
    m.shutdown()


def _view(manager: FakeManager, **settings: Any) -> LiveView:
    return create_live_view(manager, ViewSettings(port=0, **settings))


@pytest.fixture
def view(manager: FakeManager) -> Iterator[LiveView]:
    v = _view(manager)
    yield v
    v.close()


@pytest.fixture
def locked_view(manager: FakeManager) -> Iterator[LiveView]:
    v = _view(manager, token=TOKEN)
    yield v
    v.close()


def get(url: str, host: str | None = None) -> httpx.Response:
    """GET ``url`` (with the ``Host`` header ``host``), within the safety timeout."""
    return httpx.get(url, headers={"Host": host} if host else None, timeout=TIMEOUT_S)


def connected(view: LiveView) -> RawViserClient:
    """A same-origin client that viser counts as connected."""
    before = set(view.server.get_clients())
    client = RawViserClient(view.port)
    client.hello()
    wait_for(lambda: set(view.server.get_clients()) - before, TIMEOUT_S, "the client to register")
    return client


def client_id(view: LiveView, before: set[int]) -> int:
    (cid,) = set(view.server.get_clients()) - before
    return cid


def test_a_websocket_from_a_foreign_origin_is_refused(view: LiveView) -> None:
    port = view.port
    assert handshake_status(port, "http://evil.example") == 403
    assert handshake_status(port, f"http://evil.example:{port}") == 403
    assert handshake_status(port, "null") == 403
    assert handshake_status(port, None) == 403  # no Origin at all
    assert handshake_status(port, f"http://127.0.0.1:{port}") == 101  # its own page
    assert handshake_status(port, f"http://localhost:{port}", host=f"localhost:{port}") == 101


def test_a_configured_origin_is_accepted(manager: FakeManager) -> None:
    v = _view(manager, origins=("https://servo.example.org",))
    try:
        assert handshake_status(v.port, "https://servo.example.org") == 101
        assert handshake_status(v.port, "https://other.example.org") == 403
    finally:
        v.close()


def test_a_foreign_host_header_is_refused(view: LiveView) -> None:
    port = view.port
    url = f"http://127.0.0.1:{port}/"
    assert get(url, "evil.example").status_code == 400
    assert get(url, f"evil.example:{port}").status_code == 400
    assert get(url).status_code == 200
    assert get(url, f"localhost:{port}").status_code == 200
    assert get(url, f"[::1]:{port}").status_code == 200
    # DNS rebinding: the page's origin matches its (foreign) Host, still refused
    rebound = f"http://evil.example:{port}"
    assert handshake_status(port, rebound, host=f"evil.example:{port}") == 400


def test_a_configured_host_is_answered(manager: FakeManager) -> None:
    v = _view(manager, allowed_hosts=("servo.lan",))
    try:
        url = f"http://127.0.0.1:{v.port}/"
        assert get(url, f"servo.lan:{v.port}").status_code == 200
        assert get(url, "evil.example").status_code == 400
    finally:
        v.close()


def test_a_gui_update_cannot_remove_callbacks_or_change_other_props(
    view: LiveView, manager: FakeManager
) -> None:
    panel = view.panel
    client = connected(view)
    try:
        callbacks = list(panel.stop._impl.update_cb)
        assert callbacks
        dropped = view.message_filter.dropped
        client.update(panel.stop, update_cb=[])
        client.update(panel.start, is_button=False)
        client.update(panel.gain, value="0.07", sync_cb=None)  # value smuggled with a prop
        client.update(panel.preset, value="no such preset")
        client.update(panel.period, value=float("nan"))
        client.send("ShareUrlRequest")  # would publish the view through viser's tunnel
        wait_for(lambda: view.message_filter.dropped >= dropped + 6, TIMEOUT_S, "the drops")
        # a legitimate change afterwards goes through: the earlier ones were processed
        client.update(panel.gain, value="0.08")
        wait_for(lambda: panel.gain.value == "0.08", TIMEOUT_S, "the legitimate change")
        assert panel.stop._impl.update_cb == callbacks
        assert panel.start._impl.is_button is True
        assert panel.gain._impl.sync_cb is not None
        assert panel.preset.value != "no such preset"
        assert panel.period.value == panel.period.value  # not NaN
        assert view.server._share_tunnel is None
    finally:
        client.close()


def test_with_a_token_a_browser_cannot_change_anything_until_it_unlocks(
    locked_view: LiveView, manager: FakeManager
) -> None:
    view, panel = locked_view, locked_view.panel
    before = set(view.server.get_clients())
    client = connected(view)
    try:
        cid = client_id(view, before)
        assert view.access.locked(cid)
        old_gain = panel.gain.value
        dropped = view.message_filter.dropped
        client.update(panel.gain, value="0.5")
        client.update(panel.start, value=True)
        wait_for(lambda: view.message_filter.dropped >= dropped + 2, TIMEOUT_S, "the refusals")
        assert panel.gain.value == old_gain
        assert not [c for c in manager.calls if c[0] == "submit"]

        box, unlock, _relock = wait_for(lambda: view.lock.controls.get(cid), TIMEOUT_S, "lock box")
        client.update(box, value="wrong")
        client.update(unlock, value=True)
        wait_for(lambda: "Wrong token" in view.lock.notes[cid].content, TIMEOUT_S, "the refusal")
        assert view.access.locked(cid)
        assert "wrong" not in view.lock.notes[cid].content.replace("Wrong", "")

        client.update(box, value=TOKEN)
        client.update(unlock, value=True)
        wait_for(lambda: not view.access.locked(cid), TIMEOUT_S, "the unlock")
        assert view.lock.notes[cid].content == UNLOCKED_NOTE
        assert box.value == ""  # the token is not kept in the box
        client.update(panel.gain, value="0.5")
        wait_for(lambda: panel.gain.value == "0.5", TIMEOUT_S, "the change once unlocked")
    finally:
        client.close()


def test_an_unlock_is_per_browser(locked_view: LiveView) -> None:
    view, panel = locked_view, locked_view.panel
    before = set(view.server.get_clients())
    first = connected(view)
    a = client_id(view, before)
    second = connected(view)
    b = client_id(view, before | {a})
    try:
        box, unlock, _ = wait_for(lambda: view.lock.controls.get(a), TIMEOUT_S, "lock box")
        first.update(box, value=TOKEN)
        first.update(unlock, value=True)
        wait_for(lambda: not view.access.locked(a), TIMEOUT_S, "the unlock")
        assert view.access.locked(b)
        dropped = view.message_filter.dropped
        second.update(panel.gain, value="0.3")
        wait_for(lambda: view.message_filter.dropped > dropped, TIMEOUT_S, "the refusal")
        assert panel.gain.value != "0.3"
    finally:
        first.close()
        second.close()


def test_websockets_beyond_the_connection_limit_are_refused_until_one_closes(
    manager: FakeManager,
) -> None:
    """Any local process can open websockets to the view, each costing it memory and time:
    beyond `max_connections` a handshake gets 503, and a closed one makes room again."""
    v = _view(manager, max_connections=2)
    clients = [RawViserClient(v.port), RawViserClient(v.port)]
    try:
        origin = f"http://127.0.0.1:{v.port}"
        assert handshake_status(v.port, origin) == 503
        clients.pop().close()
        wait_for(lambda: handshake_status(v.port, origin) == 101, TIMEOUT_S, "room for one more")
    finally:
        for c in clients:
            c.close()
        v.close()
