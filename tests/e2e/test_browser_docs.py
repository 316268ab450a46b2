"""The API docs render in a real Chromium that may reach nothing but the server itself."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from urllib.parse import urlsplit

import pytest

from tests.support.browser import BROWSER_MARKS, chromium
from tests.support.live_server import Server

pytestmark = BROWSER_MARKS
TIMEOUT_MS = 120_000
"""Playwright's safety timeout (the page, its clicks, the screenshot): only a hang reaches it."""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = Server(tmp_path_factory.mktemp("docs") / "data")
    yield srv
    srv.terminate()


def test_the_docs_render_offline(server: Server) -> None:
    from playwright.sync_api import Route

    own = urlsplit(server.url).netloc
    blocked: list[str] = []

    def only_the_server(route: Route) -> None:
        url = route.request.url
        if urlsplit(url).netloc == own or url.startswith(("data:", "blob:")):
            route.continue_()
        else:
            blocked.append(url)
            route.abort()

    with chromium() as browser:
        tab = browser.new_page()
        tab.set_default_timeout(TIMEOUT_MS)
        tab.route("**/*", only_the_server)
        tab.goto(server.url + "/docs")
        tab.wait_for_selector(".opblock-summary-path:has-text('/api/runs')")
        tab.get_by_text("Start a run").first.click()  # expands the operation
        tab.wait_for_selector("text=Try it out")
        tab.screenshot(path=str(Path(server.data).parent / "docs.png"), full_page=True)
    assert blocked == [], f"/docs asked for outside URLs: {blocked}"
