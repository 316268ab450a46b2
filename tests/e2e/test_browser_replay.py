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
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from server.sim.columns import SampleTable
from server.sim.config import preset
from server.view import LiveView, ViewSettings, create_live_view
from server.view.geoms import body_poses
from tests.support.browser import BROWSER_MARKS, CHROMIUM, CHROMIUM_FLAGS
from tests.support.viser_page import choose, field, number_box

OUT_DIR = Path(os.environ.get("PA10_SERVO_SCREENSHOT", tempfile.gettempdir()))
SCREENSHOT = OUT_DIR / "pa10-servo-replay.png"
NUMBERS = OUT_DIR / "pa10-servo-replay.json"

pytestmark = BROWSER_MARKS

CANVAS_JS = """() => {
  const rects = [...document.querySelectorAll('canvas')].map(c => c.getBoundingClientRect());
  const r = rects.reduce((a, b) => (b.width * b.height > a.width * a.height ? b : a));
  return {x: r.x, y: r.y, width: r.width, height: r.height};
}"""


def wait_for(cond: Callable[[], Any], timeout_s: float, what: str) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.1)
    raise AssertionError(f"timed out after {timeout_s} s waiting for {what}")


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


def canvas(page: Any) -> np.ndarray:
    import cv2

    box = page.evaluate(CANVAS_JS)
    img = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_GRAYSCALE)
    x, y, w, h = (int(box[k]) for k in ("x", "y", "width", "height"))
    return np.asarray(img[y : y + h, x : x + w], dtype=float)


def test_replay_a_stored_run_from_the_page(stored: tuple[LiveView, Any, str]) -> None:
    from playwright.sync_api import sync_playwright

    view, store, run_id = stored
    table = SampleTable(*store.samples(run_id))
    end = view.scene.body_names.index("w2_link")

    def stored_end(i: int) -> np.ndarray:
        theta = np.array([table.theta_deg(j)[i] for j in range(1, 8)])
        poses = body_poses(view.model, mujoco.MjData(view.model), np.radians(theta))
        return poses.pos_m[end]

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            page = browser.new_page(viewport={"width": 1280, "height": 800})
            page.goto(view.url)
            page.get_by_text("K gain [-]").first.wait_for(timeout=30_000)
            page.get_by_role("tab", name="Replay").click(force=True)
            session = wait_for(lambda: next(iter(view.replay.sessions.values()), None), 20, "")
            choose(page, "Stored run", run_id[:8])
            page.get_by_role("button", name="Replay this run").click()
            wait_for(lambda: session.run is not None and session._shown is not None, 30, "replay")
            assert session.run.run_id == run_id

            shots, ends = [], []
            wait_for(lambda: not field(page, "t [s] (simulated)")["disabled"], 20, "the timeline")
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
                    20,
                    f"the arm posed from the stored angles at t = {t} s",
                )
                wait_for(
                    lambda i=i: abs(session.plots.cursor_of() - session.run.t_s[i]) < 1e-9,
                    20,
                    "the plot cursor at that time",
                )
                time.sleep(2.0)  # SwiftShader draws the new pose
                shots.append(canvas(page))
                ends.append(want)
            moved = float(np.linalg.norm(ends[1] - ends[0]))
            assert moved > 0.005, f"the stored postures barely differ ({moved} m)"
            changed = float((np.abs(shots[1] - shots[0]) > 25).mean())
            assert changed > 0.002, f"the canvas did not change between the times ({changed})"

            page.get_by_role("button", name="▶ Play").click()
            wait_for(lambda: session.playing, 10, "playing")
            time.sleep(6.0)  # the frame rate is averaged over 5 s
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
            assert fps > 0 and view.replay.renderer.rendered > 0
        finally:
            browser.close()
