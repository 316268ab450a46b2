"""Replay of a stored CASE 3 run in the live view, in a real headless Chromium.

The run is a real one (fast, ground-truth features) stored by the run manager. Through
the page: open the Replay tab, pick the run, replay it, type two times into the timeline:
the browser's arm is posed from the stored joint angles at each (forward kinematics of
the stored θ), the 3-D canvas changes between the two, the plot cursor follows; Play runs
it; the frame rate is written to a JSON file and a screenshot left for the README
(directory from PA10_SERVO_SCREENSHOT). Needs Debian's Chromium.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from server.sim.columns import SampleTable
from server.sim.config import preset
from server.view import LiveView, ViewSettings, create_live_view
from server.view.geoms import body_poses
from tests.support.browser import BROWSER_MARKS
from tests.support.live_server import wait_for
from tests.support.viser_page import (
    SCREENSHOT_DIR,
    choose,
    chromium_page,
    field,
    number_box,
    screenshot_grey,
)

SCREENSHOT = SCREENSHOT_DIR / "pa10-servo-replay.png"
NUMBERS = SCREENSHOT_DIR / "pa10-servo-replay.json"

pytestmark = BROWSER_MARKS


@pytest.fixture
def stored(tmp_path: Path) -> Iterator[tuple[LiveView, Any, str]]:
    """A real manager and store holding one finished CASE 3 run, and the live view."""
    from server.manager import RunManager
    from server.store import RunStore

    store = RunStore(tmp_path / "runs.sqlite3")
    manager = RunManager(store)
    manager.start()
    run_id = manager.submit(
        preset("case3", {"pace": "fast", "feature_source": "projection"}), "case3"
    )
    wait_for(lambda: store.get_run(run_id).status == "finished", 120, "the run to finish")
    view = create_live_view(manager, ViewSettings(port=0))
    try:
        yield view, store, run_id
    finally:
        view.close()
        manager.shutdown()
        store.close()


CHANGED = 0.002
"""Share of the canvas's pixels that must change (by over 25 grey levels) between poses."""


def changed_share(a: np.ndarray, b: np.ndarray) -> float:
    """Share of pixels that differ by over 25 grey levels (0 when the sizes differ)."""
    if a.shape != b.shape:
        return 0.0
    return float((np.abs(b - a) > 25).mean())


def redrawn(page: Any, before: np.ndarray) -> tuple[np.ndarray] | None:
    """(a screenshot of the canvas,) once it differs from ``before``; else None."""
    now = screenshot_grey(page)
    return (now,) if changed_share(before, now) > CHANGED else None


def test_replay_a_stored_run_from_the_page(stored: tuple[LiveView, Any, str]) -> None:
    view, store, run_id = stored
    table = SampleTable(*store.samples(run_id))
    end = view.scene.body_names.index("w2_link")

    def stored_end(i: int) -> np.ndarray:
        theta = np.array([table.theta_deg(j)[i] for j in range(1, 8)])
        poses = body_poses(view.model, mujoco.MjData(view.model), np.radians(theta))
        return poses.pos_m[end]

    with chromium_page(view.url) as page:
        page.get_by_role("tab", name="Replay").click(force=True)
        session = wait_for(
            lambda: next(iter(view.replay.sessions.values()), None), 90, "the session"
        )
        choose(page, "Stored run", run_id[:8])
        page.get_by_role("button", name="Replay this run").click()
        wait_for(lambda: session.run is not None and session._shown is not None, 90, "replay")
        assert session.run.run_id == run_id
        # Ĵ against J at the replayed instant, in this browser's Replay tab
        wait_for(lambda: "(1 × 2)" in session.jacobian.text, 90, "the replay's Ĵ table")
        page.locator("table[data-panel=jacobian] th", has_text="W1").first.wait_for()

        shots, ends = [], []
        wait_for(lambda: not field(page, "t [s] (simulated)")["disabled"], 90, "the timeline")
        shown = screenshot_grey(page)  # the replay's first instant (or the canvas before it)
        for t in (6.0, 13.0):
            box = number_box(page, "t [s] (simulated)")
            box.fill(str(t), force=True)
            box.press("Enter")
            i = session.run.index_at(t)
            want = stored_end(i)
            wait_for(
                lambda want=want: np.allclose(
                    session.overlay.frames.handles[end].position, want, atol=1e-6
                ),
                90,
                f"the arm posed from the stored angles at t = {t} s",
            )
            wait_for(
                lambda i=i: abs(session.plots.cursor_of() - session.run.t_s[i]) < 1e-9,
                90,
                "the plot cursor at that time",
            )
            # SwiftShader draws the new pose when it gets to it: until then the canvas
            # shows the one before
            (shown,) = wait_for(
                lambda before=shown: redrawn(page, before),
                90,
                f"the canvas redrawn for t = {t} s",
            )
            shots.append(shown)
            ends.append(want)
        moved = float(np.linalg.norm(ends[1] - ends[0]))
        assert moved > 0.005, f"the stored postures barely differ ({moved} m)"
        changed = changed_share(shots[0], shots[1])
        assert changed > CHANGED, f"the canvas did not change between the times ({changed})"

        page.get_by_role("button", name="▶ Play").click()
        wait_for(lambda: session.playing, 90, "playing")
        played = session.frames_total
        # Play draws new poses and hand images, however few of them a busy machine gets to
        wait_for(lambda: session.frames_total > played, 90, "a pose drawn while it plays")
        wait_for(lambda: view.replay.renderer.rendered > 0, 90, "a hand image rendered")
        time.sleep(6.0)  # the frame rate (averaged over 5 s) is measured, not asserted
        fps = session.frame_rate_hz()
        page.screenshot(path=str(SCREENSHOT))
        NUMBERS.write_text(
            json.dumps(
                {
                    "replay_fps_1_browser": round(fps, 1),
                    "rendered": view.replay.renderer.rendered,
                },
                indent=2,
            )
        )
        print(f"\nreplay: {fps:.1f} frames/s with one browser; screenshot {SCREENSHOT}")
