"""create_app: lifespan (store, manager, view hook), static web client, token, limits, CORS."""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from server.app import create_app
from server.manager import RunManager
from server.settings import Settings
from server.store import RunStore

FAST = {"feature_source": "projection", "pace": "fast"}


def settings(tmp_path: Path, **kw: Any) -> Settings:
    return Settings(**({"data_dir": tmp_path / "data", "web_dir": None} | kw))


class FakeView:
    def __init__(self, manager: RunManager, settings: Settings) -> None:
        self.manager, self.settings, self.closed = manager, settings, False

    def close(self) -> None:
        self.closed = True


def test_the_lifespan_opens_the_store_and_starts_and_closes_the_view(tmp_path: Path) -> None:
    views: list[FakeView] = []

    def factory(manager: RunManager, s: Settings) -> FakeView:
        views.append(FakeView(manager, s))
        return views[-1]

    s = settings(tmp_path)
    app = create_app(s, view_factory=factory)
    with TestClient(app) as client:
        assert (tmp_path / "data" / "runs.sqlite3").is_file()
        assert app.state.view is views[0] and views[0].manager is app.state.manager
        assert views[0].settings is s and not views[0].closed
        assert client.get("/api/health").json()["view"] is True
    assert views[0].closed and app.state.view is None


def test_a_view_that_fails_to_start_leaves_the_api_serving(tmp_path: Path) -> None:
    def broken(manager: RunManager, s: Settings) -> FakeView:
        raise OSError("port taken")

    with TestClient(create_app(settings(tmp_path), view_factory=broken)) as client:
        health = client.get("/api/health").json()
        assert health["status"] == "ok" and health["view"] is False


def test_shutdown_stops_running_runs_and_restart_keeps_them(tmp_path: Path) -> None:
    s = settings(tmp_path, flush_every_s=0.05, shutdown_timeout_s=120.0)  # a safety bound
    with TestClient(create_app(s)) as client:
        body = {"preset": "case3", "overrides": FAST | {"duration_s": 600.0}}
        run_id = client.post("/api/runs", json=body).json()["id"]
        deadline = time.monotonic() + 120.0  # only a hang takes this long
        while client.get(f"/api/runs/{run_id}").json()["n_samples"] == 0:
            assert time.monotonic() < deadline, "no samples stored"
            time.sleep(0.02)
    with RunStore(s.db_path) as store:
        rec = store.get_run(run_id)
        assert rec is not None and rec.status == "stopped"
        assert rec.reason == "stopped: the server shut down" and rec.n_samples > 0
    with TestClient(create_app(s)) as client:
        run = client.get(f"/api/runs/{run_id}").json()
        assert run["status"] == "stopped" and run["n_samples"] == rec.n_samples


def test_the_web_directory_is_served_at_the_root_after_the_api(tmp_path: Path) -> None:
    web = tmp_path / "web"
    web.mkdir()
    (web / "index.html").write_text("<h1>pa10-servo</h1>")
    with TestClient(create_app(settings(tmp_path, web_dir=web))) as client:
        assert client.get("/").text == "<h1>pa10-servo</h1>"
        assert client.get("/api/health").json()["status"] == "ok"
        assert client.get("/api/nothing").status_code == 404
        assert client.get("/../settings.py").status_code == 404
    with TestClient(create_app(settings(tmp_path, web_dir=tmp_path / "absent"))) as client:
        assert client.get("/").status_code == 404


def test_a_token_guards_every_mutating_endpoint(tmp_path: Path) -> None:
    with TestClient(create_app(settings(tmp_path, token="s3cret"))) as client:
        body = {"preset": "case3", "overrides": FAST | {"duration_s": 600.0}}
        r = client.post("/api/runs", json=body)
        assert r.status_code == 401 and r.headers["www-authenticate"] == "Bearer"
        wrong = {"Authorization": "Bearer nope"}
        assert client.post("/api/runs", json=body, headers=wrong).status_code == 401
        good = {"Authorization": "Bearer s3cret"}
        run_id = client.post("/api/runs", json=body, headers=good).json()["id"]
        assert client.get(f"/api/runs/{run_id}").status_code == 200  # reading is open
        assert client.get("/api/health").json()["auth_required"] is True
        for method, path, payload in [
            ("PATCH", "/params", {"gain": 0.1}),
            ("POST", "/pause", None),
            ("POST", "/resume", None),
            ("POST", "/stop", None),
            ("DELETE", "", None),
        ]:
            url = f"/api/runs/{run_id}{path}"
            assert client.request(method, url, json=payload).status_code == 401, (method, path)
        assert client.post(f"/api/runs/{run_id}/stop", headers=good).status_code == 202


def test_oversized_bodies_are_refused_with_413(tmp_path: Path) -> None:
    with TestClient(create_app(settings(tmp_path, max_request_bytes=2048))) as client:
        body = {"preset": "case3", "overrides": {"noise": "x" * 4000}}
        r = client.post("/api/runs", json=body)
        assert r.status_code == 413 and "2048 bytes" in r.json()["detail"]

        def chunks() -> Any:
            yield b'{"preset": "case3", "overrides": {"x": "'
            for _ in range(10):
                yield b"y" * 500
            yield b'"}}'

        r = client.post("/api/runs", content=chunks(), headers={"Content-Type": "application/json"})
        assert r.status_code == 413
        assert client.get("/api/runs").json()["runs"] == []


def test_cors_is_closed_unless_origins_are_configured(tmp_path: Path) -> None:
    preflight = {"Origin": "http://evil.example", "Access-Control-Request-Method": "POST"}
    with TestClient(create_app(settings(tmp_path))) as client:
        r = client.options("/api/runs", headers=preflight)
        assert "access-control-allow-origin" not in r.headers
    s = settings(tmp_path, cors_origins=["http://lab.example"])
    with TestClient(create_app(s)) as client:
        r = client.get("/api/health", headers={"Origin": "http://lab.example"})
        assert r.headers["access-control-allow-origin"] == "http://lab.example"
        r = client.get("/api/health", headers={"Origin": "http://evil.example"})
        assert "access-control-allow-origin" not in r.headers
