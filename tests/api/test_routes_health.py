"""GET /api/health: status, load, limits."""

from __future__ import annotations

from pathlib import Path

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings


def test_health_reports_load_and_limits(tmp_path: Path) -> None:
    s = Settings(data_dir=tmp_path, web_dir=None, max_parallel=3, max_duration_s=60.0)
    with TestClient(create_app(s)) as client:
        health = client.get("/api/health").json()
    assert health["status"] == "ok" and health["version"]
    assert (health["queued"], health["running"], health["live_run_id"]) == (0, 0, None)
    assert health["auth_required"] is False and health["view"] is False
    assert health["limits"] == {
        "max_parallel": 3,
        "max_queue": 16,
        "max_duration_s": 60.0,
        "max_samples": 200_000,
        "max_request_bytes": 1_000_000,
    }


def test_every_schema_field_documents_itself(tmp_path: Path) -> None:
    with TestClient(create_app(Settings(data_dir=tmp_path, web_dir=None))) as client:
        schemas = client.get("/openapi.json").json()["components"]["schemas"]
    ours = [
        "RunCreate", "LiveParams", "RunCreated", "RunState", "RunInfo", "RunDetail",
        "EventOut", "SamplesPage", "PresetOut", "Health", "Limits", "LiveState", "RunConfig",
    ]  # fmt: skip
    for name in ours:
        for field, spec in schemas[name]["properties"].items():
            assert spec.get("description"), f"{name}.{field} has no description"
    units = [schemas["RunConfig"]["properties"][f]["description"] for f in ("duration_s", "rho")]
    assert "[s]" in units[0] and "[deg²]" in units[1]
