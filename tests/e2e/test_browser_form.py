"""The dashboard's start form (generated from RunConfig's schema) in a real headless Chromium.

Every RunConfig field has a widget; a run started from the form with a non-default Ĵ(0) and
a sine target gets exactly those; the server's own message appears at a bad field; a form
saved as a preset survives a restart of the server (a new process on the same data
directory); a run's page starts a new run with its settings, once it has loaded that run
(its buttons never act on the run shown before). Needs Debian's Chromium.
"""

from __future__ import annotations

import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.sim.config import RunConfig
from tests.support.browser import BROWSER_MARKS, chromium, form_page, start_from_form
from tests.support.live_server import Server, wait_ended, wait_for

SCREENSHOT = Path(os.environ.get("PA10_SERVO_SCREENSHOT", tempfile.gettempdir())) / (
    "pa10-servo-start-form.png"
)

pytestmark = BROWSER_MARKS


@pytest.fixture
def browser() -> Iterator[Any]:
    with chromium() as b:
        yield b


def test_every_runconfig_field_has_a_widget(tmp_path: Path, browser: Any) -> None:
    srv = Server(tmp_path / "data")
    try:
        page = form_page(browser, srv.url)
        paths = set(
            page.eval_on_selector_all("#config-form [data-path]", "e => e.map(x => x.dataset.path)")
        )
        missing = [name for name in RunConfig.model_fields if name not in paths]
        assert not missing, f"RunConfig fields without a widget: {missing}"
        groups = page.eval_on_selector_all("#config-form legend", "e => e.map(x => x.textContent)")
        for title in ("Task", "Estimator", "Weights Φ", "Target schedule", "Camera and tracker"):
            assert title in groups
        assert "Timing" in groups
        assert not page.errors
    finally:
        srv.kill()


def test_a_run_from_the_form_gets_its_j0_and_sine_target(tmp_path: Path, browser: Any) -> None:
    srv = Server(tmp_path / "data")
    try:
        page = form_page(browser, srv.url)
        page.select_option("#f-preset", "case3")
        page.select_option("#f-target-schedule-kind", "sine")
        page.fill("#f-target-schedule-amplitude_px", "15")
        page.fill("#f-target-schedule-period_s", "4")
        # the schema's bound at once; the server's cross-field check under its field
        page.fill("#f-target-schedule-period_s", "-1")
        bad = page.locator('[data-path="target.schedule.period_s"] > .field-error')
        bad.filter(has_text="must be > 0").wait_for()
        page.fill("#f-target-schedule-period_s", "4")
        bad.filter(has_text="must be > 0").wait_for(state="detached")
        page.fill("#f-J0-0-0", "0")
        page.fill("#f-J0-0-1", "0")
        j0 = page.locator('[data-path="J0"] > .field-error')
        j0.filter(has_text="row 1 is all zeros").wait_for()
        page.fill("#f-J0-0-0", "-7.5")
        page.fill("#f-J0-0-1", "-2.25")
        j0.filter(has_text="row 1 is all zeros").wait_for(state="detached")
        page.select_option("#f-pace", "fast")
        page.select_option("#f-feature_source", "projection")
        page.fill("#f-duration_s", "2")
        preview = page.get_attribute("#target-preview", "data-points")
        assert preview and "15" in preview  # a quarter period into the sine: its amplitude
        page.screenshot(path=str(SCREENSHOT), full_page=True)
        run_id = start_from_form(page)
        with httpx.Client(base_url=srv.url, timeout=60.0) as client:
            run = wait_ended(client, run_id)
        assert run["status"] == "finished", run
        cfg = run["config"]
        assert cfg["J0"] == [[-7.5, -2.25]]
        assert cfg["target"]["schedule"] == {
            "kind": "sine",
            "amplitude_px": [15.0],
            "period_s": 4.0,
            "offset_px": None,
            "phase_deg": 0.0,
        }
        assert run["preset"] == "case3" and cfg["alpha"] == [0.0, 2e-05, 1.0]

        # "start again with these settings" on the run's page: the same config, a new run
        page.goto(f"{srv.url}/#run={run_id}")
        page.click("#d-again")
        page.wait_for_function("() => document.getElementById('d-again-msg').dataset.runId")
        again = page.get_attribute("#d-again-msg", "data-run-id")
        assert again and again != run_id
        with httpx.Client(base_url=srv.url, timeout=60.0) as client:
            assert wait_ended(client, again)["config"] == cfg
        assert not page.errors
    finally:
        srv.kill()


def test_a_runs_page_acts_on_that_run_only_once_it_is_loaded(tmp_path: Path, browser: Any) -> None:
    """Start again and Edit stay disabled until the run shown is loaded (and for no run).

    Before, they kept the run shown before: opening another run's page and pressing Start
    again before its GET came back started the previous run's settings once more.
    """
    srv = Server(tmp_path / "data")
    try:
        with httpx.Client(base_url=srv.url, timeout=60.0) as client:
            ids = []
            for gain in (0.05, 0.08):
                overrides = {"pace": "fast", "feature_source": "projection", "duration_s": 1.0}
                body = {"preset": "case3", "overrides": overrides | {"gain": gain}}
                created = client.post("/api/runs", json=body)
                assert created.status_code == 201, created.text
                ids.append(created.json()["id"])
            first, second = (wait_ended(client, run_id) for run_id in ids)
        page = form_page(browser, f"{srv.url}/#run={first['id']}")
        page.locator("#d-status.finished").wait_for()
        assert page.is_enabled("#d-again") and page.is_enabled("#d-edit")

        held: list[Any] = []  # the second run's GETs, answered only once the test says so
        opened: list[bool] = []

        def gate(route: Any) -> None:
            if opened:
                route.continue_()
            else:
                held.append(route)

        page.route(f"**/api/runs/{second['id']}", gate)
        page.evaluate(f"location.hash = 'run={second['id']}'")
        page.locator("#d-id", has_text=second["id"]).wait_for()
        wait_for(lambda: held or page.evaluate("() => false"), 90.0, "the run's GET")  # (pumps)
        assert page.is_disabled("#d-again") and page.is_disabled("#d-edit")
        opened.append(True)
        for route in held:
            route.continue_()
        page.click("#d-again")  # waits until it is enabled: the second run loaded
        page.wait_for_function("() => document.getElementById('d-again-msg').dataset.runId")
        again = page.get_attribute("#d-again-msg", "data-run-id")
        assert again and again not in ids
        with httpx.Client(base_url=srv.url, timeout=60.0) as client:
            assert wait_ended(client, again)["config"] == second["config"]

        page.evaluate(f"location.hash = 'run={'0' * 32}'")  # no such run: nothing to act on
        page.locator("#d-missing", has_text="0" * 32).wait_for()
        assert page.is_disabled("#d-again") and page.is_disabled("#d-edit")
        assert not page.errors
    finally:
        srv.kill()


def test_a_saved_preset_survives_a_server_restart(tmp_path: Path, browser: Any) -> None:
    data = tmp_path / "data"
    srv = Server(data)
    try:
        page = form_page(browser, srv.url)
        page.fill("#f-J0-0-0", "-4")
        page.fill("#f-gain", "0.08")
        page.click("#save-preset summary")
        page.fill("#preset-name", "slow J0")
        page.fill("#preset-description", "CASE 3 with another Ĵ(0)")
        page.click("#preset-save")
        page.locator("#preset-msg.ok").wait_for()
        assert page.input_value("#f-preset") == "slow J0"
        assert not page.errors
    finally:
        assert srv.terminate() == 0
    srv = Server(data)  # a new server process on the same data directory
    try:
        page = form_page(browser, srv.url)
        options = page.eval_on_selector_all("#f-preset option", "e => e.map(o => o.value)")
        assert "slow J0" in options
        page.select_option("#f-preset", "slow J0")
        assert page.input_value("#f-J0-0-0") == "-4"
        assert page.input_value("#f-gain") == "0.08"
        assert "another Ĵ(0)" in page.inner_text("#preset-desc")
        # deleting it (built-in presets have no Delete button)
        page.on("dialog", lambda d: d.accept())
        page.click("#preset-delete")
        page.locator("#preset-msg.ok").wait_for()
        options = page.eval_on_selector_all("#f-preset option", "e => e.map(o => o.value)")
        assert "slow J0" not in options
        assert page.is_hidden("#preset-delete")
        assert not page.errors
    finally:
        srv.kill()
