"""The live plots are drawn in a browser that was already open when the run started, and
again after a reset.

Regression: a plot whose series changed (its range lines' legend gets their values with
the first data) made viser 1.1's page stop drawing every plot; a browser that connected
later never saw it. The S2 and W1 curves must be drawn in their plots' canvases, in their colours.
Needs Debian's Chromium.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from server.sim.config import preset
from server.view import LiveView
from tests.support.browser import BROWSER_MARKS
from tests.support.live_server import wait_for
from tests.support.view_fakes import FakeManager, fake_live_view
from tests.support.viser_page import chromium_page

pytestmark = BROWSER_MARKS

S2_RGB = (31, 119, 180)  # the plots' first colour (server/view/plots.py PALETTE)
W1_RGB = (214, 39, 40)
PIXELS_POLL_S = 0.2
"""How often a wait that counts a plot's pixels looks again [s]."""


@pytest.fixture
def view() -> Iterator[tuple[LiveView, FakeManager]]:
    with fake_live_view() as pair:
        yield pair


COLOUR_PIXELS_JS = """([k, r, g, b]) => {
  const c = [...document.querySelectorAll('.u-wrap canvas')].filter(e => {
    const q = e.getBoundingClientRect();
    return q.width > 0 && q.x < 400;
  });
  if (c.length <= k) return 0;
  const d = c[k].getContext('2d').getImageData(0, 0, c[k].width, c[k].height).data;
  let n = 0;
  for (let i = 0; i < d.length; i += 4) {
    if (d[i + 3] > 200 && Math.abs(d[i] - r) < 40 && Math.abs(d[i + 1] - g) < 40
        && Math.abs(d[i + 2] - b) < 40) n++;
  }
  return n;
}"""
"""Pixels within 40 of (r, g, b) drawn in the k-th plot's canvas of the left panel (its
drawing area, without the HTML legend; 0 if it is not there)."""


def colour_pixels(page: Any, rgb: tuple[int, int, int], k: int) -> int:
    """Pixels of colour ``rgb`` drawn in the k-th plot.

    Read from the plot's own 2-D canvas, not from a screenshot: a screenshot composites
    the software-rendered 3-D scene too, which took over playwright's 30 s on a busy
    machine.
    """
    return int(page.evaluate(COLOUR_PIXELS_JS, [k, *rgb]))


def test_plots_draw_in_a_browser_open_before_the_run(view: tuple[LiveView, FakeManager]) -> None:
    live, manager = view
    with chromium_page(live.url, timeout_s=90.0) as page:
        wait_for(lambda: live.stats()["clients"] >= 1, 90, "the browser")
        manager.submit(
            preset(
                "case3",
                {"pace": "realtime", "duration_s": 600.0, "feature_source": "projection"},
            ),
            "case3",
        )
        wait_for(lambda: len(live.history) > 60, 180, "two seconds of plotted cycles")
        wait_for(
            lambda: colour_pixels(page, S2_RGB, 0) > 100 and colour_pixels(page, W1_RGB, 1) > 100,
            120,
            "the S2 and W1 curves drawn in the page",
            poll_s=PIXELS_POLL_S,
        )


def test_plots_draw_again_after_a_reset(view: tuple[LiveView, FakeManager]) -> None:
    """Reset empties the plots; the next run with the same plots must draw in them.

    Regression: viser's uPlot keeps the x range relative to the data's span, and a plot
    that was shown with no data at all got a NaN span (min +inf, max -inf) it never left,
    so nothing it received afterwards was drawn. The plots are never sent empty.
    """
    live, manager = view
    config = preset(
        "case3", {"pace": "realtime", "duration_s": 600.0, "feature_source": "projection"}
    )
    with chromium_page(live.url, timeout_s=90.0) as page:

        def curves() -> bool:
            return colour_pixels(page, S2_RGB, 0) > 100 and colour_pixels(page, W1_RGB, 1) > 100

        wait_for(lambda: live.stats()["clients"] >= 1, 90, "the browser")
        manager.submit(config, "case3")
        wait_for(lambda: len(live.history) > 60, 180, "two seconds of plotted cycles")
        wait_for(curves, 120, "the first run's curves drawn in the page", poll_s=PIXELS_POLL_S)
        page.get_by_role("button", name="Reset").click(timeout=90_000)
        wait_for(
            lambda: manager.live_run_id() is None and len(live.history) == 0,
            90,
            "the reset: no live run, the plots emptied",
        )
        wait_for(
            lambda: colour_pixels(page, S2_RGB, 0) < 20,
            120,
            "the S2 curve gone from the page",
            poll_s=PIXELS_POLL_S,
        )
        manager.submit(config, "case3")
        wait_for(lambda: len(live.history) > 60, 180, "two seconds of the second run")
        wait_for(curves, 120, "the second run's curves drawn in the page", poll_s=PIXELS_POLL_S)
