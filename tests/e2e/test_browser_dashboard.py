"""The dashboard in a real headless Chromium against a real server (uvicorn on a free port).

Start a realtime case2 run from the form, watch it progress, stop it, download its CSV,
run a second (fast) one and open the comparison of both. Needs Debian's Chromium
(``scripts/install-system-deps.sh test``); playwright's own browsers are never used.
"""

from __future__ import annotations

import csv
import io
import os
import re
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

import server.app
from server.settings import Settings
from server.sim.columns import sample_columns
from server.sim.config import preset
from tests.support.browser import BROWSER_MARKS, profile_page, start_from_form
from tests.support.live_server import app_in_thread, free_port, wait_ended

SCREENSHOT = Path(os.environ.get("PA10_SERVO_SCREENSHOT", tempfile.gettempdir())) / (
    "pa10-servo-dashboard.png"
)
"""Where the test leaves a full-page screenshot (directory from PA10_SERVO_SCREENSHOT)."""

# the tests share one server and one page, in order (module fixtures): one xdist worker
pytestmark = [*BROWSER_MARKS, pytest.mark.xdist_group("dashboard")]
TIMEOUT_MS = 180_000
"""Playwright's safety timeout: only a hang reaches it, never a busy machine."""


@pytest.fixture(scope="module")
def base_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real server (uvicorn in a thread, live view off) on a free loopback port."""
    port = free_port()
    settings = Settings(
        host="127.0.0.1", port=port, data_dir=tmp_path_factory.mktemp("data"), view_enabled=False
    )
    app = server.app.create_app(settings)
    assert "/api/compare.png" in app.openapi()["paths"], (
        "register server.api.routes.figures in server/app.py"
    )
    with app_in_thread(app, port) as url:
        yield url


@pytest.fixture(scope="module")
def page(base_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """A Chromium page (Debian's binary, the shared flags, a fresh profile)."""
    profile = tmp_path_factory.mktemp("chromium-profile")
    with profile_page(profile, viewport=(1500, 900), timeout_ms=TIMEOUT_MS) as pg:
        pg.goto(base_url)
        yield pg


def _start(page: Any, *, preset_name: str, source: str, pace: str, duration_s: float) -> str:
    """Fill the start form, submit it, return the new run's id."""
    page.wait_for_selector(f"#f-preset option[value={preset_name}]", state="attached")
    page.select_option("#f-preset", preset_name)
    page.select_option("#f-feature_source", source)
    page.select_option("#f-pace", pace)
    page.fill("#f-duration_s", str(duration_s))
    run_id = start_from_form(page)
    assert re.fullmatch(r"[0-9a-f]{32}", run_id)
    return run_id


def _row(page: Any, run_id: str) -> Any:
    return page.locator(f'#runs-body tr[data-run-id="{run_id}"]')


def _progress_s(page: Any, run_id: str) -> float:
    text = _row(page, run_id).locator(".progress span").inner_text()
    done = text.split("/")[0].strip()
    return float(done) if done not in {"", "—"} else 0.0


def _wait_status(page: Any, run_id: str, status: str, timeout_ms: int = TIMEOUT_MS) -> None:
    _row(page, run_id).locator(f".badge.{status}").wait_for(timeout=timeout_ms)


def _wait_images(page: Any, selectors: list[str], timeout_ms: int = TIMEOUT_MS) -> None:
    page.wait_for_function(
        "sels => sels.every(s => { const i = document.querySelector(s);"
        " return i && i.complete && i.naturalWidth > 0; })",
        arg=selectors,
        timeout=timeout_ms,
    )


def test_dashboard_start_stop_download_compare(page: Any, base_url: str) -> None:
    # a realtime run (rendered hand image + tracking): appears, progresses, stops (it lasts
    # long enough to be stopped however slowly the steps in between go)
    live_id = _start(page, preset_name="case2", source="vision", pace="realtime", duration_s=600)
    row = _row(page, live_id)
    row.wait_for()
    _wait_status(page, live_id, "running")
    page.wait_for_function(
        'id => { const r = document.querySelector(`#runs-body tr[data-run-id="${id}"]`);'
        " const t = r && r.querySelector('.progress span').textContent.split('/')[0];"
        " return parseFloat(t) >= 1.0; }",
        arg=live_id,
    )
    first = _progress_s(page, live_id)
    page.wait_for_function(  # the run progresses (fails only if it never does)
        'args => { const r = document.querySelector(`#runs-body tr[data-run-id="${args[0]}"]`);'
        " const t = r && r.querySelector('.progress span').textContent.split('/')[0];"
        " return parseFloat(t) > args[1]; }",
        arg=[live_id, first],
    )
    assert _progress_s(page, live_id) > first, "the run does not progress"

    # the row has the full id for copying, and shows a live change of α with its time
    assert row.locator("a.run-id").get_attribute("title").startswith(live_id)
    assert row.locator("button.copy-id").get_attribute("data-run-id") == live_id
    r = httpx.patch(f"{base_url}/api/runs/{live_id}/params", json={"alpha": [0.0, 0.0, 0.5]})
    assert r.status_code == 200, r.text
    row.locator("td.alpha .changed", has_text="α3 1→0.5 at").wait_for()
    assert row.locator("td.alpha").inner_text().startswith("(0, 0, 0.5)")

    # its detail while it runs: figures so far (with their time) and the hand camera
    row.locator("button", has_text="Details").click()
    _wait_images(page, ["#d-fig-joints", "#d-fig-error", "#d-fig-jacobian", "#d-camera"])
    assert re.match(r"figures at t = [0-9.]+ s", page.inner_text("#d-fig-time"))
    assert page.inner_text("#d-id") == live_id
    page.screenshot(
        path=str(SCREENSHOT.with_name("pa10-servo-dashboard-running.png")), full_page=True
    )
    row.locator("button.stop").click()
    _wait_status(page, live_id, "stopped")
    page.wait_for_selector("#d-stop", state="hidden")

    # its CSV, through the browser's download
    with page.expect_download() as info:
        row.locator("a.export-csv").click()
    download = info.value
    text = Path(download.path()).read_text()
    header = next(csv.reader(io.StringIO(text)))
    config = preset("case2", {"feature_source": "vision", "pace": "realtime", "duration_s": 600})
    assert header == sample_columns(config)
    assert len(text.splitlines()) > 10  # header + the cycles run before the stop

    # a second, fast run, then both overlaid
    fast_id = _start(page, preset_name="case3", source="projection", pace="fast", duration_s=3)
    _wait_status(page, fast_id, "finished")
    for run_id in (live_id, fast_id):
        _row(page, run_id).locator("input.select").check()
    page.click("#compare-button")
    _wait_images(page, ["#c-fig-joints", "#c-fig-error", "#c-fig-jacobian"])
    width = page.eval_on_selector("#c-fig-error", "img => img.naturalWidth")
    assert width > 0
    assert "final |e| [px]" in page.inner_text("#runs-table thead")
    finished = _row(page, fast_id).locator("td").nth(9).inner_text()
    assert re.fullmatch(r"[-0-9.e]+", finished), f"final |e| of the fast run: {finished!r}"

    page.evaluate("window.scrollTo(0, 0)")
    page.screenshot(path=str(SCREENSHOT), full_page=True)


def test_bad_run_id_shows_no_such_run(page: Any, base_url: str) -> None:
    """#run=<not an id> and an unknown 32-hex id: a message, no (broken) figures."""
    for bad in ("nope", "0" * 32):
        page.goto(f"{base_url}/#run={bad}")
        # this id's message: the one before stays shown until the hash change is handled
        page.locator("#d-missing", has_text=bad).wait_for()
        assert "no such run" in page.inner_text("#d-missing")
        assert not page.is_visible("#d-figures")
        assert not page.is_visible("#d-fig-joints")
    page.click("#d-close")


def _inside(page: Any, selector: str, width: int) -> bool:
    box = page.locator(selector).bounding_box()
    return box is not None and box["x"] >= 0 and box["x"] + box["width"] <= width


def test_narrow_viewport_and_form_checks(page: Any, base_url: str) -> None:
    """At 800 px the whole form and the Runs toolbar fit; K = 0 is refused in words."""
    page.set_viewport_size({"width": 800, "height": 900})
    try:
        page.goto(base_url)
        page.wait_for_selector("#runs-body tr")
        assert page.evaluate("document.documentElement.scrollWidth") <= 800
        for selector in (
            "#f-pace",
            "#f-feature_source",
            "#f-alpha-2",
            "#status-filter",
            "#compare-button",
        ):
            assert _inside(page, selector, 800), f"{selector} is outside the 800 px viewport"
        header = page.locator("header.top").bounding_box()
        assert header is not None and header["width"] >= 799

        n_runs = page.locator("#runs-body tr").count()
        # the presets' arrival loads case3 into the form: a gain typed before would be reset
        page.wait_for_selector("#f-preset option[value=case3]", state="attached")
        page.fill("#f-gain", "0")
        page.click("#start-button")
        page.wait_for_function(
            "() => document.getElementById('start-msg').textContent.includes('gain: must be > 0')"
        )
        assert "bad" in (page.get_attribute("#start-msg", "class") or "")
        assert page.get_attribute("#start-msg", "data-run-id") is None
        assert page.locator("#runs-body tr").count() == n_runs
    finally:
        page.set_viewport_size({"width": 1500, "height": 900})


def test_a_runs_detail_tables_show_every_column_at_laptop_width(page: Any, base_url: str) -> None:
    """At 1366 px no column of the joints or features table is scrolled out of sight.

    Before, the two tables sat side by side whenever the viewport was wider than 1100 px,
    and the joints table's last column (peak |τ|) hid behind a horizontal scroll.
    """
    with httpx.Client(base_url=base_url, timeout=30.0) as client:
        overrides = {"feature_source": "projection", "pace": "fast", "duration_s": 1}
        created = client.post("/api/runs", json={"preset": "case3", "overrides": overrides})
        assert created.status_code == 201, created.text
        run_id = created.json()["id"]
        assert wait_ended(client, run_id)["status"] == "finished"
    page.set_viewport_size({"width": 1366, "height": 900})
    try:
        page.goto(f"{base_url}/#run={run_id}")
        page.wait_for_selector("#d-joints-body tr td:nth-child(10)")
        page.wait_for_selector("#d-features-body tr td:nth-child(4)")
        widths = page.eval_on_selector_all(
            ".detail-tables > .table-wrap", "els => els.map(e => [e.scrollWidth, e.clientWidth])"
        )
        assert len(widths) == 2
        assert all(scroll <= client for scroll, client in widths), widths
    finally:
        page.set_viewport_size({"width": 1500, "height": 900})


def test_every_column_of_the_runs_table_fits_from_1100_to_1600_px(page: Any, base_url: str) -> None:
    """At 1100, 1400 and 1600 px the runs table needs no sideways scroll and every row's
    export links and actions are inside the viewport, with a seven-joint run (its motion
    shares) and a long method name among the runs.

    Before, at 1400 px the Export column was cut off (JSON half shown, NPZ hidden)."""
    with httpx.Client(base_url=base_url, timeout=30.0) as client:
        fast = {"feature_source": "projection", "pace": "fast", "duration_s": 1}
        long_name = {"method": "adaptive_gradient_projection", "feedforward": True}
        for name, overrides in (("arm7_pose", fast), ("case3", {**fast, **long_name})):
            created = client.post("/api/runs", json={"preset": name, "overrides": overrides})
            assert created.status_code == 201, created.text
            assert wait_ended(client, created.json()["id"])["status"] == "finished"
        n_runs = len(client.get("/api/runs").json()["runs"])
    try:
        for width in (1100, 1400, 1600):
            page.set_viewport_size({"width": width, "height": 900})
            page.goto(base_url)
            page.wait_for_function(
                "n => document.querySelectorAll('#runs-body tr a.export-npz').length >= n"
                " && [...document.querySelectorAll('#runs-body tr')]"
                ".some(tr => tr.textContent.includes('W2'))",  # the shares are in
                arg=n_runs,
            )
            wrap = page.eval_on_selector(
                ".table-wrap:has(#runs-table)", "e => [e.scrollWidth, e.clientWidth]"
            )
            assert wrap[0] <= wrap[1], f"the runs table scrolls at {width} px: {wrap}"
            for selector in ("a.export-csv", "a.export-json", "a.export-npz", ".actions button"):
                rights = page.eval_on_selector_all(
                    f"#runs-body tr {selector}",
                    "els => els.map(e => e.getBoundingClientRect().right)",
                )
                assert rights and max(rights) <= width, (width, selector, rights)
    finally:
        page.set_viewport_size({"width": 1500, "height": 900})
