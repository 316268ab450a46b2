"""Shared set-up of the browser tests: Debian's Chromium, headless, SwiftShader WebGL (its
binary and flags are the benches', ``bench/chromium.py``), and the dashboard's pages in it."""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest

from bench.chromium import CHROMIUM, CHROMIUM_FLAGS

BROWSER_MARKS = [
    pytest.mark.browser,
    pytest.mark.slow,
    # Outside CI a missing Chromium skips; in CI (CI=true) the test runs and fails loudly.
    pytest.mark.skipif(
        not CHROMIUM.exists() and not os.environ.get("CI"),
        reason="needs Debian chromium at /usr/bin/chromium (make test installs it as root)",
    ),
]


@contextlib.contextmanager
def chromium() -> Iterator[Any]:
    """Debian's headless Chromium (a playwright ``Browser``; each page it opens has a browser
    context of its own), closed at the end of the block."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=str(CHROMIUM), args=CHROMIUM_FLAGS)
        try:
            yield browser
        finally:
            browser.close()


def gather_errors(page: Any) -> Any:
    """``page``, with ``page.errors``: the JavaScript errors it throws from now on."""
    errors: list[str] = []
    page.on("pageerror", lambda exc: errors.append(str(exc)))
    page.errors = errors
    return page


def form_page(browser: Any, url: str) -> Any:
    """A new page of the dashboard at ``url`` once its start form is built and lists the
    presets; ``page.errors`` gathers its JavaScript errors."""
    page = browser.new_page(viewport={"width": 1500, "height": 950})
    page.set_default_timeout(90_000)  # a safety bound: only a hang reaches it
    gather_errors(page)
    page.goto(url)
    page.wait_for_selector("#f-gain")
    page.wait_for_selector("#f-preset option[value=case3]", state="attached")
    return page


STARTED_JS = """prev => { const m = document.getElementById('start-msg');
  return (m.dataset.runId && m.dataset.runId !== prev) || m.classList.contains('bad'); }"""
"""True once the start form's message names a new run, or says the server refused it."""


def start_from_form(page: Any) -> str:
    """Click the dashboard's Start and return the new run's id; fails with the form's
    message when the server refuses the run."""
    previous = page.get_attribute("#start-msg", "data-run-id")
    page.click("#start-button")
    page.wait_for_function(STARTED_JS, arg=previous)
    run_id = page.get_attribute("#start-msg", "data-run-id")
    assert run_id and run_id != previous, page.inner_text("#start-msg")
    return str(run_id)


@contextlib.contextmanager
def profile_page(profile: Path, *, viewport: tuple[int, int], timeout_ms: float) -> Iterator[Any]:
    """A blank page in Debian's headless Chromium on the fresh profile folder ``profile``
    (its --user-data-dir; downloads accepted), with playwright's safety timeout
    ``timeout_ms``. ``page.errors`` gathers its JavaScript errors: there must be none when
    the block ends."""
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(profile),
            executable_path=str(CHROMIUM),
            args=CHROMIUM_FLAGS,
            accept_downloads=True,
            viewport={"width": viewport[0], "height": viewport[1]},
        )
        page = gather_errors(context.new_page())
        page.set_default_timeout(timeout_ms)
        yield page
        context.close()
        assert not page.errors, f"JavaScript errors on the page: {page.errors}"
