"""The dashboard sized by features × joints, behind a read token, in a real headless Chromium.

A 6 × 7 run (``arm7_pose``, projection) started from the form: its page lists every joint
(range, excursion, shares, torque) and every feature (final |e|) and loads its four figures,
sized by the server for 6 × 7. The server requires the token for reads too
(``read_token``): an ``<img src>`` cannot send it, so the figures, the CSV download and a
study's figure are fetched with the header; without it the same requests are refused.
Needs Debian's Chromium (``scripts/install-system-deps.sh test``); playwright's own
browsers are never used.
"""

from __future__ import annotations

import csv
import io
import json
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

import server.app
from server.figures import figure_size_px
from server.settings import Settings
from server.sim.columns import sample_columns
from server.sim.config import preset
from tests.support.browser import BROWSER_MARKS, profile_page, start_from_form
from tests.support.live_server import app_in_thread, free_port

SCREENSHOT = Path(os.environ.get("PA10_SERVO_SCREENSHOT", tempfile.gettempdir())) / (
    "pa10-servo-dashboard-6x7.png"
)
"""Where the test leaves a full-page screenshot (directory from PA10_SERVO_SCREENSHOT)."""

pytestmark = [*BROWSER_MARKS, pytest.mark.xdist_group("dashboard-mxn")]
TIMEOUT_MS = 180_000
"""Playwright's safety timeout: only a hang reaches it, never a busy machine."""

TOKEN = "mxn-dashboard-token-0123456789"
AUTH = {"Authorization": f"Bearer {TOKEN}"}
POSE = preset("arm7_pose")
JOINTS = ["s1", "s2", "s3", "e1", "e2", "w1", "w2"]
KINDS = ("joints", "error", "jacobian", "effort")


@pytest.fixture(scope="module")
def base_url(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """A real server (uvicorn in a thread, live view off) with a token for reads too."""
    port = free_port()
    settings = Settings(
        host="127.0.0.1",
        port=port,
        data_dir=tmp_path_factory.mktemp("data"),
        view_enabled=False,
        token=TOKEN,
        read_token=True,
    )
    app = server.app.create_app(settings)
    with app_in_thread(app, port) as url:
        yield url


@pytest.fixture(scope="module")
def page(base_url: str, tmp_path_factory: pytest.TempPathFactory) -> Iterator[Any]:
    """A Chromium page whose browser holds the token (as after the Token button)."""
    profile = tmp_path_factory.mktemp("chromium-profile")
    with profile_page(profile, viewport=(1500, 1000), timeout_ms=TIMEOUT_MS) as pg:
        pg.add_init_script(f"localStorage.setItem('pa10-servo-token', {json.dumps(TOKEN)})")
        pg.on(
            "dialog", lambda d: pg.errors.append(f"unexpected dialog: {d.message}") or d.dismiss()
        )
        pg.goto(base_url)
        yield pg


def _row(page: Any, run_id: str) -> Any:
    return page.locator(f'#runs-body tr[data-run-id="{run_id}"]')


def _wait_images(page: Any, selectors: list[str]) -> None:
    page.wait_for_function(
        "sels => sels.every(s => { const i = document.querySelector(s);"
        " return i && i.complete && i.naturalWidth > 0; })",
        arg=selectors,
    )


@pytest.fixture(scope="module")
def pose_run(page: Any) -> str:
    """An arm7_pose run (6 features × 7 joints, projection, fast) started from the form."""
    page.wait_for_selector("#f-preset option[value=arm7_pose]", state="attached")
    page.select_option("#f-preset", "arm7_pose")
    page.select_option("#f-feature_source", "projection")
    page.select_option("#f-pace", "fast")
    run_id = start_from_form(page)
    _row(page, run_id).locator(".badge.finished").wait_for()
    return run_id


def test_a_six_by_seven_run_shows_every_joint_feature_and_figure(
    page: Any, base_url: str, pose_run: str
) -> None:
    _row(page, pose_run).locator("button", has_text="Details").click()
    page.wait_for_function(
        "() => document.querySelectorAll('#d-joints-body tr[data-joint]').length === 7"
        " && document.querySelectorAll('#d-features-body tr[data-feature]').length === 6"
    )
    joints = page.locator("#d-joints-body tr[data-joint]")
    assert [joints.nth(i).get_attribute("data-joint") for i in range(7)] == JOINTS
    for i in range(7):
        cells = joints.nth(i).locator("td").all_inner_texts()
        # range, reached, excursion, outside, share, measured share, Σ|u|, RMS τ, peak |τ|
        assert len(cells) == 9, cells
        assert cells[0] != "none" and "…" in cells[1]  # "lo … hi" of range and reached
        assert float(cells[2]) == 0.0 and cells[3] == "0"  # Φ2 kept every joint in range
        for text in cells[4:]:
            assert float(text) >= 0.0, cells
    features = page.locator("#d-features-body tr[data-feature]")
    names = [features.nth(i).get_attribute("data-feature") for i in range(6)]
    assert names == list(POSE.features)
    for i in range(6):
        final = float(features.nth(i).locator("td").nth(1).inner_text())
        assert 0.0 <= final <= 1.0
    summary = page.inner_text("#d-summary")
    assert "every ranged joint stayed inside" in summary
    assert "Ĵ(0) measured [px/deg]" in summary

    figures = [f"#d-fig-{kind}" for kind in KINDS]
    _wait_images(page, figures)
    for kind in KINDS:
        size = page.eval_on_selector(
            f"#d-fig-{kind}", "i => [i.naturalWidth, i.naturalHeight, i.src.slice(0, 5)]"
        )
        assert size == [*figure_size_px(kind, 6, 7), "blob:"], kind  # sized for 6 × 7
    assert page.locator("#d-figures.wide").count() == 1
    page.screenshot(path=str(SCREENSHOT), full_page=True)

    # the same figure without the token is refused: the page sent it
    url = f"{base_url}/api/runs/{pose_run}/figures/jacobian.png"
    assert httpx.get(url, timeout=60).status_code == 401
    assert httpx.get(url, headers=AUTH, timeout=60).status_code == 200


def test_downloads_and_a_study_figure_carry_the_token(
    page: Any, base_url: str, pose_run: str
) -> None:
    csv_url = f"{base_url}/api/runs/{pose_run}/export?format=csv"
    assert httpx.get(csv_url, timeout=60).status_code == 401
    with page.expect_download() as info:
        _row(page, pose_run).locator("a.export-csv").click()
    text = Path(info.value.path()).read_text()
    header = next(csv.reader(io.StringIO(text)))
    assert header == sample_columns(preset("arm7_pose", {"feature_source": "projection"}))
    assert info.value.suggested_filename.endswith(".csv")

    spec = {
        "name": "token-sweep",
        "base": {
            "preset": "case3",
            "overrides": {"feature_source": "projection", "duration_s": 1.36},
        },
        "grid": {"gain": [0.05, 0.1], "alpha.1": [0.0, 2e-4]},
    }
    r = httpx.post(f"{base_url}/api/studies", json=spec, headers=AUTH, timeout=60)
    assert r.status_code == 201, r.text
    study_id = r.json()["id"]
    page.evaluate(f"location.hash = 'study={study_id}'")
    page.locator("#sd-status.finished").wait_for(timeout=300_000)
    page.select_option("#sd-metric", "final_error_px")
    page.wait_for_function(
        "() => { const i = document.getElementById('sd-figure');"
        " return (i.dataset.figure || '').includes('final_error_px')"
        " && i.complete && i.naturalWidth > 0; }"
    )
    assert page.get_attribute("#sd-figure", "src").startswith("blob:")
    figure = f"{base_url}{page.get_attribute('#sd-figure', 'data-figure')}"
    assert httpx.get(figure, timeout=60).status_code == 401
    with page.expect_download() as info:
        page.click("#sd-csv")
    assert Path(info.value.path()).read_text().startswith("index")


def test_a_comparison_of_seven_joint_runs_loads_every_figure(
    page: Any, base_url: str, pose_run: str
) -> None:
    body = {"preset": "arm7_point", "overrides": {"feature_source": "projection", "pace": "fast"}}
    r = httpx.post(f"{base_url}/api/runs", json=body, headers=AUTH, timeout=60)
    assert r.status_code == 201, r.text
    point = r.json()["id"]
    _row(page, point).locator(".badge.finished").wait_for()
    for run_id in (pose_run, point):
        _row(page, run_id).locator("input.select").check()
    page.click("#compare-button")
    _wait_images(page, [f"#c-fig-{kind}" for kind in KINDS])
    assert page.locator("#c-figures.wide").count() == 1
    width = page.eval_on_selector("#c-fig-jacobian", "i => i.naturalWidth")
    assert width == figure_size_px("jacobian", 6, 7, n_runs=2)[0]  # the larger run's m × n
