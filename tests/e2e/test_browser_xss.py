"""Stored XSS in the live view: HTML typed into a box by one browser is shown as text, and
neither that browser nor a second one (real Chromium) runs it."""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest

from server.view import LiveView
from tests.support.browser import BROWSER_MARKS, chromium
from tests.support.live_server import wait_for
from tests.support.view_fakes import fake_live_view
from tests.support.viser_page import number_box, open_view

pytestmark = BROWSER_MARKS

PAYLOADS = (
    '<img src=x onerror="window.top.__pwned=1">',
    '<iframe srcdoc="<script>parent.__pwned=2</script>"></iframe>',
)


TIMEOUT_S = 90.0
"""Safety timeout of the waits: only a hang reaches it, never a busy machine."""


@pytest.fixture
def view() -> Iterator[LiveView]:
    with fake_live_view() as (v, _):
        yield v


def _pwned(page: Any) -> Any:
    return page.evaluate("() => window.__pwned === undefined ? null : window.__pwned")


def _frames(page: Any) -> int:
    return int(page.evaluate("() => document.querySelectorAll('iframe[srcdoc]').length"))


def _handlers(page: Any) -> int:
    """Elements with an inline onerror handler (none: the typed <img> was never made)."""
    return int(page.evaluate("() => document.querySelectorAll('[onerror]').length"))


@pytest.mark.parametrize("payload", PAYLOADS, ids=["img-onerror", "iframe-srcdoc"])
def test_typed_html_is_shown_as_text_and_never_runs(view: LiveView, payload: str) -> None:
    with chromium() as browser:
        typist = open_view(browser, view.url, viewport=(1280, 900), timeout_s=TIMEOUT_S)
        box = number_box(typist, "K gain [-]")
        box.fill(payload, force=True)
        box.press("Enter")
        wait_for(lambda: "gain" in view.panel._errors, TIMEOUT_S, "the refusal of the typed text")

        viewer = open_view(browser, view.url, viewport=(1280, 900), timeout_s=TIMEOUT_S)
        shown = "K [-]: " + repr(payload)
        for page in (viewer, typist):
            wait_for(
                lambda page=page: shown in page.evaluate("document.body.innerText"),
                TIMEOUT_S,
                "the typed text shown literally",
            )
        # no element of the payload was made: nothing of it can run, now or later
        for page in (viewer, typist):
            assert _pwned(page) is None
            assert _frames(page) == 0
            assert _handlers(page) == 0
