"""GET /api/methods, and runs with a method other than the paper's through the REST API."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from core import method_names
from server.app import create_app
from tests.support.app import app_settings
from tests.support.live_server import wait_ended

FAST = {"feature_source": "projection", "pace": "fast"}
TIMEOUT_S = 120.0
"""The safety timeout of the waits for a run's end: only a hang reaches it."""


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(app_settings(tmp_path))) as c:
        yield c


def test_methods_are_listed_the_papers_first_with_the_oracle_marked(client: TestClient) -> None:
    methods = client.get("/api/methods").json()
    assert [m["name"] for m in methods] == list(method_names())
    by = {m["name"]: m for m in methods}
    assert by["adaptive_wpinv"]["default"] and by["adaptive_wpinv"]["uses_alpha"]
    assert [m["name"] for m in methods if m["oracle"]] == ["calibrated_ibvs"]
    assert by["adaptive_gradient_projection"]["settings"] == ["k_H_deg2"]
    assert by["adaptive_wln"]["settings"] == ["wln_cap"]
    schema = client.get("/openapi.json").json()["components"]["schemas"]["RunConfig"]
    assert schema["properties"]["method"]["enum"] == list(method_names())


def test_a_run_with_a_baseline_says_which_method_ran(client: TestClient) -> None:
    body = {
        "preset": "case3",
        "overrides": FAST | {"duration_s": 1.0, "method": "adaptive_wln", "feedforward": True},
    }
    r = client.post("/api/runs", json=body)
    assert r.status_code == 201, r.text
    run = wait_ended(client, r.json()["id"], TIMEOUT_S)
    assert run["status"] == "finished", run
    assert run["config"]["method"] == "adaptive_wln" and run["config"]["feedforward"] is True
    assert run["summary"]["method"] == "adaptive_wln" and run["summary"]["oracle"] is False
    doc = client.get(f"/api/runs/{run['id']}/export", params={"format": "json"}).json()
    assert doc["config"]["method"] == "adaptive_wln"
    assert doc["summary"]["method"] == "adaptive_wln" and doc["summary"]["feedforward"] is True


@pytest.mark.parametrize(
    ("overrides", "loc"),
    [
        ({"method": "ibvs"}, ["body", "overrides", "method"]),
        ({"k_H_deg2": -1.0}, ["body", "overrides", "k_H_deg2"]),
        ({"wln_cap": 0.5}, ["body", "overrides", "wln_cap"]),
        ({"method": "adaptive_pinv", "strict_limits": True}, ["body", "overrides"]),
    ],
)
def test_bad_method_settings_are_422_naming_the_field(
    client: TestClient, overrides: dict[str, Any], loc: list[str]
) -> None:
    r = client.post("/api/runs", json={"preset": "case3", "overrides": FAST | overrides})
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"][: len(loc)] == loc, r.json()


def test_the_method_is_locked_while_a_run_runs(client: TestClient) -> None:
    body = {"preset": "case3", "overrides": FAST | {"duration_s": 300.0, "method": "adaptive_pinv"}}
    run_id = client.post("/api/runs", json=body).json()["id"]
    r = client.patch(f"/api/runs/{run_id}/params", json={"method": "adaptive_wln"})
    assert r.status_code == 422  # not a live field
    r = client.patch(f"/api/runs/{run_id}/params", json={"alpha": [0, 1, 0]})
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "alpha"], r.text
    assert "has no (α1, α2, α3)" in r.json()["detail"][0]["msg"]
    assert client.patch(f"/api/runs/{run_id}/params", json={"gain": 0.1}).status_code == 200
    client.post(f"/api/runs/{run_id}/stop")
    run = wait_ended(client, run_id, TIMEOUT_S)
    assert run["config"]["method"] == "adaptive_pinv"
