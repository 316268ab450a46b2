"""The live view's control lock in a real headless Chromium, with a token set.

A browser that has not unlocked sees the live run with every shared control disabled
(greyed, not editable; a slider's number box too: inert, neither focused nor clicked),
even one the panel enables meanwhile (Resume once the run is paused), and a change of K
sent past the page is not applied (no event is stored); a wrong token is refused without
showing or logging what was typed or the token; after unlocking with the right token the
controls are enabled as the panel has them (Start stays disabled while a run is live),
the same change is applied and stored as an event; "Lock again" disables them again.
Needs Debian's Chromium.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator
from typing import Any

import pytest

from server.sim.config import preset
from server.view import LiveView
from tests.support.browser import BROWSER_MARKS
from tests.support.live_server import wait_for
from tests.support.view_fakes import FakeManager, fake_live_view
from tests.support.viser_client import RawViserClient
from tests.support.viser_page import chromium_page, field, number_box

TOKEN = "lock-test-t0ken-9f2"
WRONG = "not-the-token-55"

pytestmark = BROWSER_MARKS

SHARED = ("K gain [-]", "α3 torque Φ3 [-]", "Target schedule")
"""Shared controls the test finds by label (text boxes and a dropdown)."""
SLIDERS = ("K slider [-]", "Target A [px]")
"""Shared sliders: their track is disabled, and their number box made inert by the view's
style (viser 1.1 disables only the track: `server.view.widgets.DISABLED_SLIDER_BOX_CSS`)."""

SLIDER_DISABLED_JS = """(label) => {
  const l = [...document.querySelectorAll('label')].find(e => e.textContent.includes(label));
  if (!l) return null;
  const thumb = l.parentElement.parentElement.parentElement.querySelector('[role=slider]');
  return thumb ? thumb.getAttribute('aria-disabled') === 'true' : null;
}"""


BOX_EDITABLE_JS = """(label) => {
  const l = [...document.querySelectorAll('label')].find(e => e.textContent.includes(label));
  if (!l) return null;
  const row = l.parentElement.parentElement.parentElement;
  const box = row.querySelector('.mantine-NumberInput-input');
  if (!box) return null;
  box.focus();
  const focused = document.activeElement === box;
  box.blur();
  const r = box.getBoundingClientRect();
  const hit = document.elementFromPoint(r.x + r.width / 2, r.y + r.height / 2);
  return {focused: focused, clicked: hit === box};
}"""
"""Whether a slider's number box takes the keyboard (focus) and the mouse (a click there)."""


def slider_disabled(page: Any, label: str) -> bool:
    """Whether the slider labelled ``label`` is disabled in the page: its track, and its
    number box neither focused nor clicked (else the box is checked to take both)."""
    state = page.evaluate(SLIDER_DISABLED_JS, label)
    assert state is not None, f"no slider labelled {label!r}"
    box = page.evaluate(BOX_EDITABLE_JS, label)
    assert box is not None, f"no number box beside the slider {label!r}"
    if state:
        assert box == {"focused": False, "clicked": False}, f"{label}'s box editable: {box}"
    else:
        assert box == {"focused": True, "clicked": True}, f"{label}'s box not editable: {box}"
    return bool(state)


@pytest.fixture
def locked() -> Iterator[tuple[LiveView, FakeManager, str]]:
    with fake_live_view(token=TOKEN) as (view, manager):
        run_id = manager.submit(
            preset(
                "case3", {"pace": "realtime", "duration_s": 600.0, "feature_source": "projection"}
            ),
            "case3",
        )
        wait_for(lambda: view.state.status == "running", 90, "the run to be live")
        yield view, manager, run_id


def gain_events(manager: FakeManager, run_id: str) -> list[Any]:
    return [e for e in manager.events[run_id] if e.kind == "set" and "gain" in e.payload]


def test_a_locked_browser_changes_nothing_until_it_unlocks(
    locked: tuple[LiveView, FakeManager, str], caplog: pytest.LogCaptureFixture
) -> None:
    view, manager, run_id = locked
    caplog.set_level(logging.DEBUG)
    with chromium_page(view.url, viewport=(1280, 900), timeout_s=90.0) as page:
        page.get_by_text("Read-only in this browser").first.wait_for(timeout=90_000)
        text = page.evaluate("document.body.innerText")
        assert "Torque" in text or "Live plots" in text  # it sees the live run

        # every shared control is shown disabled in the locked browser
        wait_for(lambda: field(page, "K gain [-]")["disabled"], 90, "K shown disabled")
        for label in SHARED:
            assert field(page, label)["disabled"], f"{label} is enabled while locked"
        for label in SLIDERS:
            assert slider_disabled(page, label), f"{label} is enabled while locked"
        for name in ("Pause", "Stop", "Reset"):
            assert page.get_by_role("button", name=name, exact=True).is_disabled(), name
        # the panel enables Resume for everyone when the run pauses: not here
        manager.pause(run_id)
        wait_for(lambda: not view.panel.resume.disabled, 90, "Resume enabled by the panel")
        # a mark sent after that change: once the page shows it, it has the change too
        mark = view.server.gui.add_markdown("lock-test: after Resume was enabled")
        page.get_by_text("lock-test: after Resume was enabled").wait_for(timeout=90_000)
        assert page.get_by_role("button", name="Resume", exact=True).is_disabled()
        mark.remove()
        manager.resume(run_id)
        wait_for(lambda: view.panel.resume.disabled, 90, "Resume disabled again")

        # a change of K sent past the disabled box (a script on the page): dropped, no event
        raw = RawViserClient(view.port)
        try:
            raw.hello()
            dropped = view.message_filter.dropped
            raw.update(view.panel.gain, value="0.12")
            wait_for(lambda: view.message_filter.dropped > dropped, 90, "the refusal")
        finally:
            raw.close()
        k = manager.snapshot(run_id).k  # a change would be applied at the next cycle
        wait_for(lambda: manager.snapshot(run_id).k > k + 2, 90, "cycles after the refusal")
        assert gain_events(manager, run_id) == []
        assert manager.snapshot(run_id).gain == 0.05

        # a wrong token: refused, nothing of it (or of the token) shown anywhere
        number_box(page, "API token").fill(WRONG, force=True)
        page.get_by_role("button", name="Unlock controls").click()
        page.get_by_text("Wrong token").first.wait_for(timeout=90_000)
        html = page.content()
        assert WRONG not in html and TOKEN not in html
        assert field(page, "API token")["value"] == ""
        assert view.access.locked(next(iter(view.server.get_clients())))

        # the right token: unlocked; the same change is applied and stored
        number_box(page, "API token").fill(TOKEN, force=True)
        page.get_by_role("button", name="Unlock controls").click()
        page.get_by_text("Unlocked").first.wait_for(timeout=90_000)
        assert TOKEN not in page.content()
        wait_for(lambda: not field(page, "K gain [-]")["disabled"], 90, "K enabled")
        for label in SHARED:
            assert not field(page, label)["disabled"], f"{label} still disabled"
        for label in SLIDERS:
            assert not slider_disabled(page, label), f"{label} still disabled"
        assert page.get_by_role("button", name="Stop", exact=True).is_enabled()
        assert page.get_by_role("button", name="Start", exact=True).is_disabled()  # live run
        box = number_box(page, "K gain [-]")
        box.fill("0.12", force=True)
        box.press("Enter")
        wait_for(lambda: gain_events(manager, run_id), 90, "the change stored as an event")
        assert gain_events(manager, run_id)[0].payload == {"gain": 0.12}

        # locked again: disabled again
        page.get_by_role("button", name="Lock again").click()
        page.get_by_text("Read-only in this browser").first.wait_for(timeout=90_000)
        wait_for(lambda: field(page, "K gain [-]")["disabled"], 90, "K disabled again")
        assert slider_disabled(page, "K slider [-]")
        assert page.get_by_role("button", name="Stop", exact=True).is_disabled()
    logged = "\n".join(r.getMessage() for r in caplog.records)
    assert WRONG not in logged and TOKEN not in logged
