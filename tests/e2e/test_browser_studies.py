"""The dashboard's Studies section in a real headless Chromium against a real server.

Start a 2 × 2 study from the form, watch it finish, sort its table, see its heat map,
have a bad value refused with the field named, and open one of its runs. Needs Debian's
Chromium (``scripts/install-system-deps.sh test``); playwright's own browsers are never
used.
"""

from __future__ import annotations

import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from tests.support.browser import BROWSER_MARKS, profile_page
from tests.support.live_server import Server

SCREENSHOT = Path(os.environ.get("PA10_SERVO_SCREENSHOT", tempfile.gettempdir())) / (
    "pa10-servo-studies.png"
)
pytestmark = [*BROWSER_MARKS, pytest.mark.xdist_group("studies-browser")]
TIMEOUT_MS = 180_000
"""Playwright's safety timeout: only a hang reaches it, never a busy machine."""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = Server(tmp_path_factory.mktemp("data"))
    yield srv
    srv.kill()


@pytest.fixture(scope="module")
def page(server: Server, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    profile = tmp_path_factory.mktemp("chromium-profile")
    with profile_page(profile, viewport=(1500, 1000), timeout_ms=TIMEOUT_MS) as pg:
        pg.goto(server.url)
        yield pg


def fill_study(page: Any, field1: str, values1: str, field2: str, values2: str) -> None:
    page.wait_for_selector("#s-preset option[value=case3]", state="attached")
    page.select_option("#s-preset", "case3")
    page.fill("#s-name", "browser-sweep")
    page.fill("#s-field1", field1)
    page.fill("#s-values1", values1)
    page.fill("#s-field2", field2)
    page.fill("#s-values2", values2)
    page.fill("#s-repeats", "1")
    page.fill("#s-duration", "1.36")  # past the first target step (1 s): the arm moves
    page.select_option("#s-source", "projection")


def test_start_watch_sort_and_open_a_study(page: Any) -> None:
    fill_study(page, "alpha.1", "0, 2e-4", "gain", "0.05, 0.1")
    page.click("#study-start")
    page.wait_for_function(
        "() => document.getElementById('study-msg').textContent.includes('4 runs')"
    )
    page.locator("#study-card").wait_for(state="visible")
    assert re.fullmatch(r"#study=[0-9a-f]{32}", page.evaluate("location.hash"))
    page.locator("#sd-status.finished").wait_for(timeout=240_000)  # generous: a busy machine
    page.wait_for_function("() => document.querySelectorAll('#sd-body tr').length === 4")
    headers = page.locator("#sd-head th").all_inner_texts()
    assert "alpha.1 [deg²]" in headers and "gain [-]" in headers
    assert any(h.startswith("final_error_px [px]") for h in headers)
    # the list of studies was fetched just before the study's own card: it shows the end
    # at its next refresh
    page.locator("#studies-body .progress", has_text="4/4 done").wait_for()
    assert page.locator("#studies-body tr").count() == 1

    # sortable: gain descending puts 0.1 first
    gain_col = headers.index("gain [-]")
    page.click("#sd-head th[data-col=gain]")
    page.click("#sd-head th[data-col=gain]")
    cells = page.locator(f"#sd-body tr td:nth-child({gain_col + 1})").all_inner_texts()
    assert cells == ["0.1", "0.1", "0.05", "0.05"]

    # the heat map of the chosen metric
    page.select_option("#sd-metric", "motion_share.s2")
    page.wait_for_function(
        "() => { const i = document.getElementById('sd-figure');"
        " return (i.dataset.figure || '').includes('motion_share.s2')"
        " && i.complete && i.naturalWidth > 0; }"
    )
    assert "heatmap.png" in page.get_attribute("#sd-figure", "data-figure")
    page.screenshot(path=str(SCREENSHOT), full_page=True)

    # open one of its runs: the run's page, as for any run
    first_run = page.locator("#sd-body a.run-link").first
    run_id = first_run.get_attribute("title")
    first_run.click()
    page.wait_for_function(f"() => location.hash === '#run={run_id}'")
    page.locator("#detail-card").wait_for(state="visible")
    page.wait_for_function(
        f"() => document.getElementById('d-id').textContent.includes('{run_id[:8]}')"
    )


def test_a_bad_value_is_refused_with_the_field_named(page: Any) -> None:
    fill_study(page, "gain", "0.05, 7", "", "")
    page.click("#study-start")
    page.wait_for_function(
        "() => document.getElementById('study-msg').textContent.startsWith('refused')"
    )
    text = page.locator("#study-msg").inner_text()
    assert "gain" in text and "7" in text
    assert page.locator("#studies-body tr").count() == 1  # nothing was started
