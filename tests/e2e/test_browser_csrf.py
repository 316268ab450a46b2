"""A hostile web page the operator opens, in Chromium, against a real server without a token.

The page comes from another origin (another port of 127.0.0.1, as a local dev server or a
rebound name would be) and tries every request a page can send without a CORS preflight:
a fetch with no Content-Type (FastAPI then reads the body as JSON), a text/plain fetch, a
``sendBeacon``, a text/plain form post crafted to be valid JSON, a PATCH/DELETE (those need
a preflight, which is never granted), and a websocket to the live view. None may start or
change a run (docs/SECURITY.md, "Cross-site REST requests", "Cross-site websockets").
"""

from __future__ import annotations

import http.server
import threading
from collections.abc import Iterator

import httpx
import pytest

from tests.support.browser import BROWSER_MARKS, chromium
from tests.support.live_server import Server, free_port, wait_for

pytestmark = BROWSER_MARKS

TIMEOUT_S = 120.0
"""Safety bound of the waits: only a hang reaches it."""

PAGE = """<!doctype html><html><body>
<iframe name="sink"></iframe>
<form id="f" method="POST" enctype="text/plain" target="sink" action="API/api/runs">
<input name='{"overrides":{"x":"' value='"},"overrides":{},"preset":"case1"}'>
</form>
<script>
const api = "API";
const body = JSON.stringify({preset: "case1"});
window.results = {};
const note = (k, v) => { window.results[k] = String(v); };
fetch(api + "/api/runs", {method: "POST", mode: "no-cors", body: new Blob([body])})
  .then(() => note("fetch_blob", "sent"), (e) => note("fetch_blob", e));
fetch(api + "/api/runs", {method: "POST", mode: "no-cors",
                          headers: {"Content-Type": "text/plain"}, body})
  .then(() => note("fetch_text", "sent"), (e) => note("fetch_text", e));
fetch(api + "/api/presets", {method: "POST", mode: "no-cors",
      body: new Blob([JSON.stringify({name: "evil", preset: "case1"})])})
  .then(() => note("fetch_preset", "sent"), (e) => note("fetch_preset", e));
fetch(api + "/api/runs/RUN", {method: "DELETE"})
  .then((r) => note("delete", r.status), (e) => note("delete", "refused"));
fetch(api + "/api/runs/RUN/params", {method: "PATCH", body: JSON.stringify({gain: 1.5})})
  .then((r) => note("patch", r.status), (e) => note("patch", "refused"));
note("beacon", navigator.sendBeacon(api + "/api/runs", new Blob([body])));
document.querySelector("iframe").addEventListener("load", () => note("form", "loaded"));
document.getElementById("f").submit();
const ws = new WebSocket("WS");
ws.onopen = () => note("ws", "open");
ws.onerror = () => note("ws", "error");
</script></body></html>"""


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    root = tmp_path_factory.mktemp("csrf")
    srv = Server(root / "data", root / "server.log", view=True)  # no token: the default
    yield srv
    srv.terminate()


@pytest.fixture
def hostile_page(server: Server) -> Iterator[str]:
    """The URL of the attacker's page, served from another port of 127.0.0.1."""
    html = PAGE.replace("API", server.url).replace("WS", f"ws://127.0.0.1:{server.view_port}")

    class Handler(http.server.BaseHTTPRequestHandler):
        def do_GET(self) -> None:
            data = html.replace("RUN", self.path.strip("/").split("?")[0]).encode()
            self.send_response(200)
            self.send_header("Content-Type", "text/html; charset=utf-8")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data)

        def log_message(self, *args: object) -> None:
            pass

    port = free_port()
    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", port), Handler)
    thread = threading.Thread(target=httpd.serve_forever, daemon=True)
    thread.start()
    try:
        yield f"http://127.0.0.1:{port}"
    finally:
        httpd.shutdown()
        httpd.server_close()


def test_a_page_of_another_origin_changes_nothing(server: Server, hostile_page: str) -> None:
    with httpx.Client(base_url=server.url, timeout=60.0) as api:
        r = api.post("/api/runs", json={"preset": "case1", "overrides": {"duration_s": 600.0}})
        assert r.status_code == 201  # a script without Origin may (no token is set)
        run_id = r.json()["id"]
        wait_for(
            lambda: api.get(f"/api/runs/{run_id}").json()["status"] == "running",
            TIMEOUT_S,
            "the operator's run to start",
        )
        with chromium() as browser:
            page = browser.new_page()
            page.set_default_timeout(90_000)  # a safety bound: only a hang reaches it
            page.goto(f"{hostile_page}/{run_id}")
            page.wait_for_function(
                "['fetch_blob', 'fetch_text', 'fetch_preset', 'delete', 'patch', 'beacon',"
                " 'form', 'ws'].every((k) => k in window.results)"
            )
            results = page.evaluate("window.results")
        assert results["ws"] == "error"
        assert results["delete"] == "refused" and results["patch"] == "refused"  # preflight
        runs = api.get("/api/runs").json()["runs"]
        assert [r["id"] for r in runs] == [run_id]  # nothing started
        run = api.get(f"/api/runs/{run_id}").json()
        assert run["status"] == "running" and run["config"]["gain"] != 1.5
        assert run["events"] == []
        assert "evil" not in [p["name"] for p in api.get("/api/presets").json()]
        api.post(f"/api/runs/{run_id}/stop")
