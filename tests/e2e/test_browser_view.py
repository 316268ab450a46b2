"""The viser live view in a real headless Chromium while a real-time run is live.

Checks the controls are there, changes the gain K through the page and finds the
change stored as an event of the run, shares the state with a second browser and a
reload, refuses a bad typed value with a message, measures the stream rates with a
browser connected, and saves a screenshot whose 3-D canvas is not blank (and one of the
panel showing the message). Needs Debian's Chromium; playwright's own browsers
are never used.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

from server.view import LiveView, ViewSettings, create_live_view
from tests.support import live_server
from tests.support.browser import BROWSER_MARKS
from tests.support.viser_page import (
    CANVAS_JS,
    SCREENSHOT_DIR,
    chromium_page,
    field,
    number_box,
    screenshot_rgb,
)

SCREENSHOT = SCREENSHOT_DIR / "pa10-servo-live-view.png"
"""Where the test leaves its screenshot (directory from PA10_SERVO_SCREENSHOT)."""
PANEL_SCREENSHOT = SCREENSHOT_DIR / "pa10-servo-live-view-panel.png"
"""The control panel after a bad value was typed (its message shown)."""
RATES = SCREENSHOT_DIR / "pa10-servo-live-view-rates.json"
"""The stream rates measured with the browser connected."""

pytestmark = BROWSER_MARKS

CONTROLS = [
    "Preset",
    "Start",
    "Pause",
    "Resume",
    "Stop",
    "Reset",
    "log₁₀ α1 [-]",
    "α1 manipulability Φ1 [-]",
    "α2 joint range Φ2 [deg²]",
    "α3 torque Φ3 [-]",
    "K slider [-]",
    "K gain [-]",
    "Target schedule",
    "Target A [px]",
    "ρ estimator [deg²]",
    "Duration [s]",
    "Ĵ(0) v/S2 [px/deg]",
    "W1 angle and its range [deg]",
    "Image error e [px]",
    "Torque τ [N·m]",
]


TIMEOUT_S = 90.0
"""The safety timeout of every wait: only a hang reaches it, never a busy machine."""


def wait_for(cond: Callable[[], Any], what: str, timeout_s: float = TIMEOUT_S) -> Any:
    return live_server.wait_for(cond, timeout_s, what)


@pytest.fixture
def live(tmp_path: Path) -> Iterator[tuple[LiveView, Any, Any]]:
    """A real run manager and store with the live view on a free port."""
    from server.manager import RunManager
    from server.store import RunStore

    store = RunStore(tmp_path / "runs.sqlite3")
    manager = RunManager(store, image_every=2)
    manager.start()
    view = create_live_view(manager, ViewSettings(port=0))
    try:
        yield view, manager, store
    finally:
        view.close()
        manager.shutdown()
        store.close()


def canvas_std(page: Any) -> float:
    """Pixel standard deviation of viser's 3-D canvas; the page is saved as `SCREENSHOT`."""
    page.screenshot(path=str(SCREENSHOT))
    return float(screenshot_rgb(page, page.evaluate(CANVAS_JS)).std())


def test_live_view_in_chromium(live: tuple[LiveView, Any, Any]) -> None:
    view, manager, store = live
    from server.sim.config import preset

    # a realtime run simulates no faster than the wall clock, so it ends only once the test
    # has taken its whole length: RunConfig's longest (1 h) outlasts any test's timeouts
    run_id = manager.submit(preset("case3", {"pace": "realtime", "duration_s": 3600.0}), "case3")
    wait_for(lambda: view.state.status == "running", "the run to be live")
    with chromium_page(view.url, timeout_s=TIMEOUT_S) as page:
        text = wait_for(
            lambda: (t := page.evaluate("document.body.innerText")) and "Torque" in t and t,
            "the plots",
        )
        missing = [c for c in CONTROLS if c not in text]
        assert not missing, f"controls missing from the page: {missing}"
        assert page.get_by_role("button", name="Reset", exact=True).count() == 1
        assert field(page, "ρ estimator [deg²]")["disabled"]  # next run only
        assert "apply to the next run" in text

        # stream rates with a browser connected
        wait_for(lambda: view.stats()["clients"] >= 1, "the browser to connect")
        # poses and images stream while a browser watches (the rates themselves are
        # measured by bench/live_timing.py, not asserted: these VMs stall at times)
        rates = wait_for(
            lambda: (r := view.stats())["poses_hz"] > 0 and r["image_hz"] > 0 and r,
            "poses and images streamed",
        )
        RATES.write_text(json.dumps(rates, indent=2))
        print(f"\nlive view rates with a browser connected: {rates}")

        # the gain through the GUI, typed in scientific notation, recorded as an event
        box = number_box(page, "K gain [-]")
        box.fill("1.2e-1", force=True)  # a real input event; skip waiting for a still frame
        box.press("Enter")
        wait_for(
            lambda: any(e.payload == {"gain": 0.12} for e in store.events(run_id)),
            "the gain change stored as an event",
        )
        wait_for(lambda: manager.snapshot(run_id).gain == 0.12, "the run to use K")
        wait_for(lambda: field(page, "K slider [-]")["value"] == "0.12", "the K slider")

        # a bad value is refused with a message naming the field and its range
        alpha3 = number_box(page, "α3 torque Φ3 [-]")
        alpha3.fill("-1e9", force=True)
        message = "α3 [-]: -1e9 is out of range (allowed α3 ≥ 0); not applied"
        wait_for(lambda: message in page.evaluate("document.body.innerText"), message)
        alpha3.scroll_into_view_if_needed()
        page.screenshot(path=str(PANEL_SCREENSHOT))
        alpha3.fill("1", force=True)
        wait_for(lambda: message not in page.evaluate("document.body.innerText"), "fixed")
        assert not any("alpha" in e.payload for e in store.events(run_id))

        # the 3-D canvas is drawn (viser fades in; SwiftShader is slow)
        # ... with the hand camera in view at the top of the control panel
        page.get_by_text("Hand camera").first.evaluate("e => e.scrollIntoView(true)")
        std = wait_for(lambda: (s := canvas_std(page)) > 25.0 and s, "a drawn canvas")
        print(f"3-D canvas pixel std {std:.1f}; screenshot {SCREENSHOT}")

        # shared with a second browser, and kept over a reload
        other = page.context.browser.new_page(viewport={"width": 800, "height": 600})
        other.goto(view.url)
        other.set_default_timeout(TIMEOUT_S * 1000)
        other.get_by_text("K gain [-]").first.wait_for()
        wait_for(lambda: field(other, "K gain [-]")["value"] == "1.2e-1", "K")
        other.close()
        page.reload()
        page.get_by_text("K gain [-]").first.wait_for()
        wait_for(lambda: field(page, "K gain [-]")["value"] == "1.2e-1", "K")
        assert view.state.status == "running"
