"""Replay frame rate with 1 and with 3 browsers: prints JSON lines (a benchmark, not a test).

Stores one finished CASE 3 run (fast pace, ground-truth features) through a real run
manager, starts the live view on a free loopback port and opens it in N headless
Chromium pages (Debian's, through playwright). Each page replays the run at 1× from the
start (through its replay session, as its Replay button does); after a warm-up the bench
reads, over a 5 s window, each page's frame rate (new poses drawn for that browser per
second: at 1× at most one per stored cycle, 1 / 34 ms = 29.4 Hz), the view loop's rate
and the replay images rendered per second. A frame's poses reach every browser of its
session; SwiftShader's own drawing rate in the page is not measured.

Usage: ``python bench/replay_fps.py [--browsers 1 3] [--window 5]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import tempfile
import time
from pathlib import Path
from typing import Any

from chromium import CHROMIUM, CHROMIUM_FLAGS
from live_timing import wait_for

import server  # noqa: F401  (MUJOCO_GL as the server picks it)
from server.sim.config import preset


def measure(view: Any, run_id: str, n_browsers: int, window_s: float) -> dict[str, Any]:
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            pages = []
            for _ in range(n_browsers):
                page = browser.new_page(viewport={"width": 1280, "height": 800})
                page.goto(view.url)
                page.get_by_text("K gain [-]").first.wait_for(timeout=60_000)
                pages.append(page)
            sessions = wait_for(
                lambda: (
                    len(view.replay.sessions) >= n_browsers and list(view.replay.sessions.values())
                ),
                60,
                "the replay sessions",
            )
            for s in sessions:
                s.start(run_id)
                s.set_speed(1.0)
                s.toggle()
            time.sleep(2.0)  # warm-up
            rendered0 = view.replay.renderer.rendered
            time.sleep(window_s + 0.2)
            fps = [round(s.frame_rate_hz(), 1) for s in sessions]
            rendered = (view.replay.renderer.rendered - rendered0) / window_s
            stats = view.stats()
            for page in pages:
                page.close()
        finally:
            browser.close()
    return {
        "browsers": n_browsers,
        "replay_fps_per_browser": fps,
        "replay_fps_min": min(fps),
        "images_rendered_per_s": round(rendered, 1),
        "view_loop_hz": round(stats["loop_hz"], 1),
        "view_cpu_pct": round(stats["view_cpu_pct"], 1),
        "ideal_fps_at_1x": round(1.0 / 0.034, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--browsers", type=int, nargs="+", default=[1, 3])
    parser.add_argument("--window", type=float, default=5.0, help="averaging window [s]")
    args = parser.parse_args()

    from server.manager import RunManager
    from server.store import RunStore
    from server.view import ViewSettings, create_live_view

    tmp = Path(tempfile.mkdtemp(prefix="pa10-replay-bench-"))
    store = RunStore(tmp / "runs.sqlite3")
    manager = RunManager(store)
    manager.start()
    view = None
    try:
        run_id = manager.submit(
            preset("case3", {"pace": "fast", "feature_source": "projection"}), "case3"
        )
        wait_for(lambda: store.get_run(run_id).status == "finished", 300, "the stored run")
        view = create_live_view(manager, ViewSettings(port=0))
        print(
            json.dumps(
                {
                    "machine": platform.machine(),
                    "cpus": os.cpu_count(),
                    "load_avg_1min": round(os.getloadavg()[0], 2),
                }
            )
        )
        for n in args.browsers:
            print(json.dumps(measure(view, run_id, n, args.window)), flush=True)
    finally:
        if view is not None:
            view.close()
        manager.shutdown()
        store.close()
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
