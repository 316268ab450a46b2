"""/api/presets (built-in and saved) and POST /api/configs/validate."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.sim.config import PRESETS, preset

FAST = {"pace": "fast", "feature_source": "projection", "duration_s": 0.5}


def _client(tmp_path: Path, **settings: Any) -> TestClient:
    return TestClient(create_app(Settings(data_dir=tmp_path, web_dir=None, **settings)))


def _mine() -> dict[str, Any]:
    return preset("case3", {"J0": [[-8.0, -2.0]], "duration_s": 12.0}).model_dump(mode="json")


def test_presets_list_name_description_and_full_config(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        presets = client.get("/api/presets").json()
        assert [p["name"] for p in presets] == [
            "case1",
            "case2",
            "case3",
            "arm7_point",
            "arm7_pose",
            "arm7_limits",
        ]
        for p in presets:
            description, config = PRESETS[p["name"]]
            assert p["description"] == description
            assert p["config"] == json.loads(config.model_dump_json())
            assert p["builtin"] is True and p["created_at"] is None
        one = client.get("/api/presets/case2").json()
        assert one["config"]["alpha"] == [0.0, 0.0, 1.0]
        r = client.get("/api/presets/case9")
        assert r.status_code == 404 and "case1, case2, case3" in r.json()["detail"]


def test_a_saved_preset_is_listed_started_from_and_survives_a_restart(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        r = client.post(
            "/api/presets", json={"name": "my J0", "description": "d", "config": _mine()}
        )
        assert r.status_code == 201, r.text
        assert r.headers["location"] == "/api/presets/my J0"
        assert r.json()["builtin"] is False and r.json()["created_at"]
        run = client.post("/api/runs", json={"preset": "my J0", "overrides": FAST})
        assert run.status_code == 201, run.text
        detail = client.get(f"/api/runs/{run.json()['id']}").json()
        assert detail["preset"] == "my J0"
        assert detail["config"]["J0"] == [[-8.0, -2.0]]
        assert detail["config"]["duration_s"] == 0.5  # the override wins
    with _client(tmp_path) as client:  # a new server on the same data directory
        names = [p["name"] for p in client.get("/api/presets").json()]
        assert names == [*PRESETS, "my J0"]
        saved = client.get("/api/presets/my J0").json()
        assert saved["config"] == _mine() and saved["description"] == "d"


def test_saving_refuses_a_taken_name_a_builtin_name_and_a_bad_config(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        body = {"name": "mine", "config": _mine()}
        assert client.post("/api/presets", json=body).status_code == 201
        again = client.post("/api/presets", json=body)
        assert again.status_code == 409 and "delete it first" in again.json()["detail"]
        builtin = client.post("/api/presets", json={"name": "case3", "config": _mine()})
        assert builtin.status_code == 422
        assert builtin.json()["detail"][0]["loc"] == ["body", "name"]
        for bad_name in ("", " lead", "a/b", "x" * 65):
            r = client.post("/api/presets", json={"name": bad_name, "config": _mine()})
            assert r.status_code == 422, bad_name
        bad = _mine() | {"J0": [[1.0]]}
        r = client.post("/api/presets", json={"name": "bad", "config": bad})
        assert r.status_code == 422 and "J0" in r.text
        assert [p["name"] for p in client.get("/api/presets").json()][-1] == "mine"


def test_deleting_a_saved_preset_but_never_a_builtin(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        client.post("/api/presets", json={"name": "gone", "config": _mine()})
        assert client.delete("/api/presets/gone").status_code == 204
        assert client.delete("/api/presets/gone").status_code == 404
        assert client.get("/api/presets/gone").status_code == 404
        r = client.delete("/api/presets/case1")
        assert r.status_code == 409 and "built-in" in r.json()["detail"]
        unknown = client.post("/api/runs", json={"preset": "gone", "overrides": FAST})
        assert unknown.status_code == 422
        assert unknown.json()["detail"][0]["loc"] == ["body", "preset"]
        assert "case1, case2, case3" in unknown.json()["detail"][0]["msg"]


def test_saving_and_deleting_need_the_token_when_the_server_has_one(tmp_path: Path) -> None:
    with _client(tmp_path, token="s3cret") as client:
        body = {"name": "mine", "config": _mine()}
        assert client.post("/api/presets", json=body).status_code == 401
        auth = {"Authorization": "Bearer s3cret"}
        assert client.post("/api/presets", json=body, headers=auth).status_code == 201
        assert client.delete("/api/presets/mine").status_code == 401
        assert client.delete("/api/presets/mine", headers=auth).status_code == 204


@pytest.mark.parametrize(
    ("config", "loc", "words"),
    [
        ({"gain": 0.0}, ["body", "config", "gain"], "greater than 0"),
        (
            {"target": {"schedule": {"kind": "sine", "amplitude_px": [5.0], "period_s": -1.0}}},
            ["body", "config", "target", "schedule", "period_s"],  # as typed: no union tag
            "greater than 0",
        ),
        ({"J0": [[1.0, 2.0, 3.0]]}, ["body", "config", "J0"], "expected 1 row(s) × 2"),
    ],
)
def test_validate_names_the_invalid_field_with_the_schemas_message(
    tmp_path: Path, config: dict[str, Any], loc: list[Any], words: str
) -> None:
    with _client(tmp_path) as client:
        r = client.post("/api/configs/validate", json={"config": config})
        assert r.status_code == 422, r.text
        errors = r.json()["detail"]
        assert any(e["loc"] == loc and words in e["msg"] for e in errors), errors
        assert client.get("/api/runs").json()["runs"] == []  # nothing started


def test_validate_returns_the_full_config_a_run_would_get(tmp_path: Path) -> None:
    with _client(tmp_path) as client:
        r = client.post(
            "/api/configs/validate", json={"preset": "case1", "overrides": {"gain": 0.1}}
        )
        assert r.status_code == 200, r.text
        expected = preset("case1", {"gain": 0.1}).model_dump(mode="json")
        assert r.json()["config"] == expected
