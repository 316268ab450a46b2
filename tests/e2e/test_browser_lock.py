"""The live view's control lock in a real headless Chromium, with a token set.

A browser that has not unlocked sees the live run but its change of K is not applied
(no event is stored, its box shows the run's K again); a wrong token is refused without
showing or logging what was typed or the token; after unlocking with the right token the
same change is applied and stored as an event. Needs Debian's Chromium.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable, Iterator
from typing import Any

import pytest

from server.sim.config import preset
from server.view import LiveView, ViewSettings, create_live_view
from tests.support.browser import BROWSER_MARKS, CHROMIUM, CHROMIUM_FLAGS
from tests.support.view_fakes import FakeManager
from tests.support.viser_page import field, number_box

TOKEN = "lock-test-t0ken-9f2"
WRONG = "not-the-token-55"

pytestmark = BROWSER_MARKS


def wait_for(cond: Callable[[], Any], timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


@pytest.fixture
def locked() -> Iterator[tuple[LiveView, FakeManager, str]]:
    manager = FakeManager()
    view = create_live_view(manager, ViewSettings(port=0, token=TOKEN))
    run_id = manager.submit(
        preset("case3", {"pace": "realtime", "duration_s": 600.0, "feature_source": "projection"}),
        "case3",
    )
    try:
        wait_for(lambda: view.state.status == "running", 30, "the run to be live")
        yield view, manager, run_id
    finally:
        view.close()
        manager.shutdown()


def gain_events(manager: FakeManager, run_id: str) -> list[Any]:
    return [e for e in manager.events[run_id] if e.kind == "set" and "gain" in e.payload]


def test_a_locked_browser_changes_nothing_until_it_unlocks(
    locked: tuple[LiveView, FakeManager, str], caplog: pytest.LogCaptureFixture
) -> None:
    from playwright.sync_api import sync_playwright

    view, manager, run_id = locked
    caplog.set_level(logging.DEBUG)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 900})
            page.goto(view.url)
            page.get_by_text("K gain [-]").first.wait_for(timeout=30_000)
            page.get_by_text("Read-only in this browser").first.wait_for(timeout=20_000)
            text = page.evaluate("document.body.innerText")
            assert "Torque" in text or "Live plots" in text  # it sees the live run

            # a locked browser's change of K: dropped, put back, no event
            dropped = view.message_filter.dropped
            number_box(page, "K gain [-]").focus()
            page.keyboard.press("Control+A")
            page.keyboard.type("0.12")  # each keystroke is sent, refused and put back
            wait_for(lambda: view.message_filter.dropped > dropped, 15, "the refusal")
            wait_for(lambda: field(page, "K gain [-]")["value"] == "0.05", 15, "K put back")
            time.sleep(1.0)  # a change would be applied at the next cycle (34 ms)
            assert gain_events(manager, run_id) == []
            assert manager.snapshot(run_id).gain == 0.05

            # a wrong token: refused, nothing of it (or of the token) shown anywhere
            number_box(page, "API token").fill(WRONG, force=True)
            page.get_by_role("button", name="Unlock controls").click()
            page.get_by_text("Wrong token").first.wait_for(timeout=15_000)
            html = page.content()
            assert WRONG not in html and TOKEN not in html
            assert field(page, "API token")["value"] == ""
            assert view.access.locked(next(iter(view.server.get_clients())))

            # the right token: unlocked; the same change is applied and stored
            number_box(page, "API token").fill(TOKEN, force=True)
            page.get_by_role("button", name="Unlock controls").click()
            page.get_by_text("Unlocked").first.wait_for(timeout=15_000)
            assert TOKEN not in page.content()
            box = number_box(page, "K gain [-]")
            box.fill("0.12", force=True)
            box.press("Enter")
            wait_for(lambda: gain_events(manager, run_id), 15, "the change stored as an event")
            assert gain_events(manager, run_id)[0].payload == {"gain": 0.12}
        finally:
            browser.close()
    logged = "\n".join(r.getMessage() for r in caplog.records)
    assert WRONG not in logged and TOKEN not in logged
