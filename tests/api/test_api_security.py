"""Hostile requests to the REST API (TestClient): Host allow-list, strict types, schedules
the run could not evaluate, short error echoes, the read token."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings

FAST = {"feature_source": "projection", "pace": "fast"}
TINY_SINE = {"schedule": {"kind": "sine", "amplitude_px": [5.0], "period_s": 5e-324}}


def settings(tmp_path: Path, **kw: Any) -> Settings:
    base: dict[str, Any] = {"data_dir": tmp_path, "web_dir": None, "flush_every_s": 0.1}
    return Settings(**(base | kw))


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(settings(tmp_path))) as c:
        yield c


def post(client: TestClient, **overrides: Any) -> Any:
    return client.post("/api/runs", json={"preset": "case3", "overrides": FAST | overrides})


def locs(response: Any) -> list[list[Any]]:
    return [e["loc"] for e in response.json()["detail"]]


def test_a_foreign_host_gets_400_and_nothing_changes(tmp_path: Path) -> None:
    s = settings(tmp_path, allowed_hosts=[])
    with TestClient(create_app(s), base_url="http://127.0.0.1:8000") as c:
        evil = {"Host": "evil.example"}
        r = c.post("/api/runs", json={"preset": "case3", "overrides": FAST}, headers=evil)
        assert r.status_code == 400
        assert "Host" in r.json()["detail"]
        assert c.get("/api/runs", headers={"Host": "evil.example:8000"}).status_code == 400
        assert c.get("/api/runs").json()["runs"] == []
        for ok in ("127.0.0.1:8000", "localhost", "LOCALHOST:1", "[::1]:8000"):
            assert c.get("/api/health", headers={"Host": ok}).status_code == 200, ok


def test_configured_hosts_are_answered(tmp_path: Path) -> None:
    s = settings(tmp_path, allowed_hosts=["servo.lan"])
    with TestClient(create_app(s), base_url="http://servo.lan") as c:
        assert c.get("/api/health").status_code == 200
        assert c.get("/api/health", headers={"Host": "evil.example"}).status_code == 400


@pytest.mark.parametrize(
    ("overrides", "loc"),
    [
        ({"gain": "0.1"}, "gain"),
        ({"gain": True}, "gain"),
        ({"seed": 1.0}, "seed"),
        ({"seed": "1"}, "seed"),
        ({"strict_limits": 1}, "strict_limits"),
        ({"strict_limits": "true"}, "strict_limits"),
        ({"alpha": ["0", 0, 1]}, "alpha"),
        ({"image_width_px": 320.0}, "image_width_px"),
        ({"active_joints": [2.0, 6]}, "active_joints"),
    ],
)
def test_strings_and_booleans_are_not_coerced(
    client: TestClient, overrides: dict[str, Any], loc: str
) -> None:
    r = post(client, **overrides)
    assert r.status_code == 422, r.text
    assert any(loc in map(str, where) for where in locs(r)), r.text


def test_ints_are_still_numbers(client: TestClient) -> None:
    r = post(client, gain=1, alpha=[0, 0, 1], duration_s=1)
    assert r.status_code == 201, r.text


def test_a_sine_the_run_cannot_evaluate_is_refused_in_post(client: TestClient) -> None:
    r = post(client, target=TINY_SINE)
    assert r.status_code == 422, r.text
    assert ["body", "overrides", "target"] in locs(r)
    assert "period_s" in r.text
    r = client.post("/api/runs", json={"config": FAST | {"target": TINY_SINE}})
    assert r.status_code == 422, r.text
    assert ["body", "config", "target"] in locs(r)


def test_a_sine_the_run_cannot_evaluate_is_refused_in_patch(client: TestClient) -> None:
    r = post(client, duration_s=600.0)
    assert r.status_code == 201
    run_id = r.json()["id"]
    try:
        deadline = time.monotonic() + 120  # only a hang takes this long
        while client.get(f"/api/runs/{run_id}").json()["status"] != "running":
            assert time.monotonic() < deadline
            time.sleep(0.02)
        r = client.patch(f"/api/runs/{run_id}/params", json={"target": TINY_SINE})
        assert r.status_code == 422, r.text
        assert "period_s" in r.text
        r = client.patch(f"/api/runs/{run_id}/params", json={"gain": "0.1"})
        assert r.status_code == 422, r.text
        assert client.get(f"/api/runs/{run_id}").json()["status"] == "running"
    finally:
        client.post(f"/api/runs/{run_id}/stop")


def test_error_bodies_echo_only_a_short_excerpt(client: TestClient) -> None:
    big = "x" * 100_000
    for body in (
        {"preset": big},
        {"preset": "case3", "overrides": {big: 1}},
        {"preset": "case3", "overrides": {"pace": big}},
        {"config": {big: 1}},
    ):
        r = client.post("/api/runs", json=body)
        assert r.status_code == 422, r.text[:200]
        assert len(r.content) < 2_000, len(r.content)


def test_the_read_token_guards_reads(tmp_path: Path) -> None:
    with TestClient(create_app(settings(tmp_path, token="s3cret", read_token=True))) as c:
        assert c.get("/api/runs").status_code == 401
        assert c.get("/api/presets").status_code == 401
        assert c.get("/api/health").status_code == 200  # liveness stays open
        auth = {"Authorization": "Bearer s3cret"}
        assert c.get("/api/runs", headers=auth).status_code == 200
    with TestClient(create_app(settings(tmp_path / "b", token="s3cret"))) as c:
        assert c.get("/api/runs").status_code == 200  # default: reads are open


def test_a_change_from_a_page_of_another_origin_is_refused(client: TestClient) -> None:
    body = {"preset": "case3", "overrides": FAST | {"duration_s": 1.0}}
    r = client.post("/api/runs", json=body, headers={"Origin": "http://evil.example"})
    assert r.status_code == 403, r.text
    r = client.post("/api/runs", content=b'{"preset": "case3"}', headers={"Origin": "null"})
    assert r.status_code == 403
    assert client.get("/api/runs").json()["runs"] == []
    assert client.get("/api/runs", headers={"Origin": "http://evil.example"}).status_code == 200
    own = client.post("/api/runs", json=body, headers={"Origin": "http://testserver"})
    assert own.status_code == 201, own.text


def test_the_first_read_after_the_disk_recovers_shows_the_stored_end(tmp_path: Path) -> None:
    """A run whose end could not be stored (full disk) reads as ended once the retry that
    the read itself makes succeeds, not as the stale 'running' read before it."""
    from types import SimpleNamespace

    from server.api.routes.runs import _status
    from server.sim.types import RunStatus
    from server.store import RunStore

    store = RunStore(tmp_path / "runs.sqlite3")
    run_id = store.create_run({"a": 1}, status="running")
    stale = store.get_run(run_id)
    assert stale is not None

    def retry(rid: str) -> None:  # the manager's retry: the end is stored now
        store.finish_run(rid, "failed", "storing the run failed: disk full")

    manager = SimpleNamespace(is_active=lambda rid: False, ended_unstored=retry, store=store)
    status, reason = _status(stale, manager)  # type: ignore[arg-type]
    assert status == RunStatus.FAILED and reason is not None and "disk full" in reason
    store.close()


def test_unexpected_errors_are_json_and_say_nothing_of_the_server(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from server.store import RunStore

    def broken(*args: Any, **kwargs: Any) -> Any:
        raise OSError(5, "Input/output error", "/secret/path/runs.sqlite3")

    with TestClient(create_app(settings(tmp_path)), raise_server_exceptions=False) as c:
        monkeypatch.setattr(RunStore, "list_runs", broken)
        r = c.get("/api/runs")
        assert r.status_code == 503 and r.headers["content-type"] == "application/json"
        assert "storage error" in r.json()["detail"] and "/secret" not in r.text
        monkeypatch.setattr(RunStore, "list_runs", lambda *a, **k: 1 / 0)
        r = c.get("/api/runs")
        assert r.status_code == 500 and r.json()["detail"].startswith("internal error")
