"""The 3-D scene in a real headless Chromium: how large and how visible the arm is by default.

The arm's footprint is measured, not guessed: two screenshots of the default view, one with
the arm's bodies hidden, differ exactly where the arm is drawn. Its share of the 3-D canvas
and its contrast against what it covers are written to a JSON file (directory from
PA10_SERVO_SCREENSHOT) and must clear generous thresholds. Needs Debian's Chromium.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest

from server.view import LiveView
from tests.support.browser import BROWSER_MARKS
from tests.support.live_server import wait_for
from tests.support.view_fakes import fake_live_view
from tests.support.viser_page import SCREENSHOT_DIR, chromium_page, screenshot_grey

SCENE_NUMBERS = SCREENSHOT_DIR / "pa10-servo-scene.json"
"""The arm's measured share of the canvas and its contrast."""

ARM_BODIES = ("base", "s1_link", "s2_link", "s3_link", "e1_link", "e2_link", "w1_link", "w2_link")
MIN_FRACTION = 0.05
"""Least share of the 3-D canvas the arm must cover in the default view [-]
(measured: 0.07 in a 1280 × 800 window)."""
MIN_CONTRAST = 40.0
"""Least mean difference of grey level between the arm and what it hides [0–255]."""

pytestmark = BROWSER_MARKS


@pytest.fixture
def view() -> Iterator[LiveView]:
    with fake_live_view() as (view, _):
        yield view


def still_canvas(page: Any) -> np.ndarray:
    """The canvas once two screenshots in a row agree (viser's fade-in is over, however
    slowly this machine draws); the timeout only catches a canvas that never settles."""
    last = screenshot_grey(page)

    def settled() -> tuple[np.ndarray] | None:
        nonlocal last
        now = screenshot_grey(page)
        same = now.shape == last.shape and float(np.abs(now - last).max()) <= 2.0
        last = now
        return (now,) if same else None

    (still,) = wait_for(settled, 90, "the canvas to settle")
    return np.asarray(still)


def test_the_arm_is_large_and_contrasted_in_the_default_view(view: LiveView) -> None:
    scene = view.scene
    for label in scene.marks.labels.values():  # measure the arm itself, not its labels
        label.visible = False
    arm = [scene.body_names.index(name) for name in ARM_BODIES]
    with chromium_page(view.url, ready_text="Hand camera") as page:
        wait_for(lambda: screenshot_grey(page).std() > 25.0, 90, "a drawn canvas")
        with_arm = still_canvas(page)  # viser fades new nodes in
        for b in arm:
            scene.frames.handles[b].visible = False

        def arm_mask() -> np.ndarray | None:
            without = screenshot_grey(page)
            mask = np.abs(with_arm - without) > 25.0
            return (mask, without) if mask.mean() > 0.01 else None

        mask, without = wait_for(arm_mask, 90, "the arm to disappear")
        without = still_canvas(page)
        mask = np.abs(with_arm - without) > 25.0
    fraction = float(mask.mean())
    contrast = float(np.abs(with_arm - without)[mask].mean())
    numbers = {
        "canvas_px": [int(mask.shape[1]), int(mask.shape[0])],
        "arm_fraction_of_canvas": round(fraction, 4),
        "arm_mean_contrast_grey_levels": round(contrast, 1),
    }
    SCENE_NUMBERS.write_text(json.dumps(numbers, indent=2))
    print(f"\narm in the default view: {numbers}")
    assert fraction > MIN_FRACTION, numbers
    assert contrast > MIN_CONTRAST, numbers
