"""A 6 × 7 run (arm7_pose: three marker corners, all seven joints) live in a real Chromium.

The page must show an angle plot (with its range) for every active joint, the 6 × 7 table
of Ĵ against J with its row and column labels and the relative error, and the hand image
with every tracked point drawn: a green cross at each corner the view reports and a red
ring at its desired point, in the picture the page shows; plot data reaches the page. A
screenshot and a JSON file of what was sent are written (directory from
PA10_SERVO_SCREENSHOT); the plot data's rate is bench/view_bandwidth.py's to measure and
its budget tests/unit/test_view_plots.py's to test (on a fake clock). The run is the
preset's own (the ArUco tracker on the rendered hand image: an in-process run renders only
for a tracker), real time, so the view follows it as it would any live run. Needs Debian's
Chromium.
"""

from __future__ import annotations

import json
import re
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from server.sim.config import preset
from server.view import LiveView
from server.view.images import DESIRED_RGB, TRACKED_RGB
from tests.support.browser import BROWSER_MARKS
from tests.support.live_server import wait_for
from tests.support.view_fakes import FakeManager, fake_live_view
from tests.support.viser_page import SCREENSHOT_DIR, chromium_page, screenshot_rgb

pytestmark = BROWSER_MARKS

SCREENSHOT = SCREENSHOT_DIR / "pa10-servo-live-view-arm7-pose.png"
NUMBERS = SCREENSHOT_DIR / "pa10-servo-live-view-arm7-pose.json"
JOINTS = ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
FEATURES = ("c0.u", "c0.v", "c1.u", "c1.v", "c2.u", "c2.v")
TIMEOUT_S = 180.0
"""Safety timeout of every wait: only a hang reaches it, never a busy machine."""

PLOT_TITLES_JS = "() => [...document.querySelectorAll('.u-title')].map(e => e.textContent)"
TABLE_JS = """() => {
  const t = document.querySelector('table[data-panel=jacobian]');
  if (!t) return null;
  const head = [...t.querySelectorAll('thead th')].map(e => e.textContent.trim());
  const rows = [...t.querySelectorAll('tbody tr')].map(r => ({
    label: r.querySelector('th').textContent.trim(),
    cells: [...r.querySelectorAll('td')].map(c => c.textContent.trim()),
  }));
  const text = t.parentElement.innerText;
  return {head, rows, text};
}"""
HAND_IMAGE_JS = """() => {
  const label = [...document.querySelectorAll('p')]
    .find(e => e.textContent.startsWith('Hand camera (legend'));
  if (!label) return null;
  const img = label.parentElement.querySelector('img');
  if (!img || !img.naturalWidth) return null;
  const r = img.getBoundingClientRect();
  return {x: r.x, y: r.y, width: r.width, height: r.height,
          natural: [img.naturalWidth, img.naturalHeight]};
}"""


@pytest.fixture
def pose_run() -> Iterator[tuple[LiveView, FakeManager, str]]:
    with fake_live_view() as (view, manager):
        config = preset("arm7_pose", {"pace": "realtime", "duration_s": 600.0})
        yield view, manager, manager.submit(config, "arm7_pose")


def marks_shown(page: Any, view: LiveView) -> dict[str, Any] | None:
    """Where the page's hand image has the marks of every point the view reports drawn.

    The image is read back from the page (a screenshot of the <img>, scaled to the hand
    image's own pixels); each tracked point needs green (its cross) and each desired point
    red (its ring) within a few pixels. None until all are there.
    """
    points = list(view.image_points)
    box = page.evaluate(HAND_IMAGE_JS)
    if box is None or len(points) != 3:
        return None
    import cv2

    shown = screenshot_rgb(page, box)
    w, h = box["natural"]
    img = cv2.resize(shown, (w, h), interpolation=cv2.INTER_AREA).astype(int)

    def has(xy: np.ndarray, rgb: tuple[int, int, int], r: int) -> bool:
        u, v = (round(float(c)) for c in xy)
        patch = img[max(0, v - r) : v + r + 1, max(0, u - r) : u + r + 1].reshape(-1, 3)
        return bool(patch.size and np.any(np.abs(patch - rgb).max(axis=1) < 60))

    for p in points:
        if p.desired_px is None or not np.all(np.isfinite(p.tracked_px)):
            return None
        if not (has(p.tracked_px, TRACKED_RGB, 3) and has(p.desired_px, DESIRED_RGB, 9)):
            return None
    return {"points": [p.name for p in points], "image_px": [w, h]}


def test_a_6_by_7_run_in_the_view(
    pose_run: tuple[LiveView, FakeManager, str], caplog: pytest.LogCaptureFixture
) -> None:
    view, manager, run_id = pose_run
    wait_for(lambda: view.state.status == "running", TIMEOUT_S, "the run to be live")
    with chromium_page(view.url, viewport=(1400, 900), timeout_s=TIMEOUT_S) as page:
        wait_for(
            lambda: view.plots.layout is not None and view.plots.layout.n == 7,
            TIMEOUT_S,
            "the 6 × 7 plots",
        )
        assert view.plots.layout.feature_names() == list(FEATURES)

        # an angle plot with its range for every active joint
        want = [f"{a} angle and its range [deg]" for a in JOINTS]
        titles = wait_for(
            lambda: (t := page.evaluate(PLOT_TITLES_JS)) and all(w in t for w in want) and t,
            TIMEOUT_S,
            "a plot per joint in the page",
        )
        assert "Ĵ's error ‖Ĵ−J‖/‖J‖ (6 × 7) [-]" in titles
        assert not any(t.startswith("Ĵ (solid)") for t in titles)

        # the 6 × 7 table, labelled, with numbers once Ĵ is measured (explore, then adapt)
        table = wait_for(
            lambda: (
                (t := page.evaluate(TABLE_JS))
                and len(t["rows"]) == 6
                and all(c != "–" for r in t["rows"] for c in r["cells"])
                and t
            ),
            TIMEOUT_S,
            "the 6 × 7 table of Ĵ against J, with numbers",
        )
        assert table["head"] == ["", *JOINTS]
        assert [r["label"] for r in table["rows"]] == list(FEATURES)
        assert all(len(r["cells"]) == 7 for r in table["rows"])
        match = re.search(r"‖Ĵ−J‖/‖J‖ = ([0-9.]+)", table["text"])
        assert match is not None and float(match.group(1)) >= 0.0
        assert "(6 × 7)" in table["text"]

        # every tracked point on the hand image the page shows
        manager.pause(run_id)  # the arm holds still: the picture and the points agree
        shown = wait_for(lambda: marks_shown(page, view), TIMEOUT_S, "every point drawn")
        assert shown["points"] == ["c0", "c1", "c2"]
        manager.resume(run_id)

        wait_for(lambda: view.plots.bytes_sent > 0, TIMEOUT_S, "plot data sent")
        close = page.locator(".mantine-Notification-root button")  # SwiftShader's warning
        if close.count():
            close.first.click()
        page.screenshot(path=str(SCREENSHOT))
    numbers = {
        "layout": "6 x 7 (arm7_pose, ArUco tracker, realtime)",
        "plot_bytes_sent_per_browser": view.plots.bytes_sent,
        "jacobian_texts_sent": view.jacobian.sent,
    }
    failed = [r.getMessage() for r in caplog.records if "tick failed" in r.getMessage()]
    assert not failed, failed  # the view drew every cycle (the panel took the 6 × 7 run)
    NUMBERS.write_text(json.dumps(numbers, indent=2))
    print(f"\n6 x 7 view: {numbers}; screenshot {SCREENSHOT}")
