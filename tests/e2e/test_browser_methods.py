"""The control method in the dashboard, in a real headless Chromium against a real server.

The start form offers every method (the paper's the default); a run started from it with a
baseline and feed-forward gets exactly those; the runs table and a run's page say which
method ran, mark the oracle, and show no α for a method without one. Needs Debian's Chromium.
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from core import method_names
from tests.support.browser import BROWSER_MARKS, chromium, form_page, start_from_form
from tests.support.live_server import Server, wait_ended

pytestmark = BROWSER_MARKS


@pytest.fixture
def browser() -> Iterator[Any]:
    with chromium() as b:
        yield b


def test_the_method_is_chosen_in_the_form_and_shown_with_the_run(
    tmp_path: Path, browser: Any
) -> None:
    srv = Server(tmp_path / "data")
    try:
        page = form_page(browser, srv.url)
        page.wait_for_selector("#f-method")
        options = page.eval_on_selector_all("#f-method option", "e => e.map(o => o.value)")
        assert [o for o in options if o] == list(method_names())
        assert page.input_value("#f-method") == "adaptive_wpinv"
        page.select_option("#f-preset", "case3")
        page.select_option("#f-method", "adaptive_wln")
        page.check("#f-feedforward")
        page.select_option("#f-pace", "fast")
        page.select_option("#f-feature_source", "projection")
        page.fill("#f-duration_s", "1")
        run_id = start_from_form(page)
        with httpx.Client(base_url=srv.url, timeout=60.0) as client:
            run = wait_ended(client, run_id)
            assert run["status"] == "finished", run
            assert run["config"]["method"] == "adaptive_wln" and run["config"]["feedforward"]
            body = {
                "preset": "case3",
                "overrides": {
                    "method": "calibrated_ibvs",
                    "pace": "fast",
                    "feature_source": "projection",
                    "duration_s": 1.0,
                },
            }
            oracle_id = client.post("/api/runs", json=body).json()["id"]
            wait_ended(client, oracle_id)
        page.reload()
        row = page.locator(f'#runs-body tr[data-run-id="{run_id}"]')
        row.locator(".method", has_text="adaptive_wln + FF").wait_for()
        assert row.locator("td.alpha").inner_text().strip() == "—"  # WLN has no α
        oracle = page.locator(f'#runs-body tr[data-run-id="{oracle_id}"] .method.oracle')
        oracle.filter(has_text="calibrated_ibvs (oracle)").wait_for()
        page.goto(f"{srv.url}/#run={run_id}")
        page.locator("#d-config", has_text="adaptive_wln").wait_for()
        page.locator("#d-config", has_text="WLN weight cap").wait_for()
        assert not page.errors, page.errors
    finally:
        srv.kill()
