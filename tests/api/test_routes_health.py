"""GET /api/health: status, load, limits."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.sim.live import LIVE_FIELDS
from server.sim.types import RunStatus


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
        "max_study_runs": 10_000,
        "max_study_samples": 10_000_000,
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


def _resolve(schemas: dict[str, Any], spec: dict[str, Any]) -> dict[str, Any]:
    ref = spec.get("$ref")
    return schemas[ref.rsplit("/", 1)[-1]] if ref else spec


def _numeric(schemas: dict[str, Any], spec: dict[str, Any]) -> bool:
    """Whether a property holds numbers (directly, nullable, or as the values of a map/list)."""
    spec = _resolve(schemas, spec)
    if spec.get("type") in ("number", "integer"):
        return True
    for key in ("anyOf", "oneOf"):
        if any(_numeric(schemas, s) for s in spec.get(key, [])):
            return True
    inner = [spec.get("additionalProperties"), spec.get("items"), *spec.get("prefixItems", [])]
    return any(isinstance(s, dict) and s and _numeric(schemas, s) for s in inner)


UNIT = re.compile(r"\[(-|s|ms|px|deg|N·m|px/deg|deg²|1/s)\]")


def test_every_numeric_summary_field_names_its_unit(tmp_path: Path) -> None:
    """RunSummary (and what it nests) in the OpenAPI schema: each number has a [unit]."""
    with TestClient(create_app(Settings(data_dir=tmp_path, web_dir=None))) as client:
        schemas = client.get("/openapi.json").json()["components"]["schemas"]
    checked = 0
    for name in ("RunSummary", "JointRangeUse"):
        for field, spec in schemas[name]["properties"].items():
            if _numeric(schemas, spec):
                assert UNIT.search(spec.get("description", "")), f"{name}.{field}: no [unit]"
                checked += 1
    assert checked >= 25  # the walk found the fields (a renamed schema would find none)
    # the run and run-list responses carry the typed summary, not a free-form object
    for name in ("RunInfo", "RunDetail"):
        refs = [s.get("$ref", "") for s in schemas[name]["properties"]["summary"]["anyOf"]]
        assert "#/components/schemas/RunSummary" in refs


def test_health_names_the_run_statuses(tmp_path: Path) -> None:
    with TestClient(create_app(Settings(data_dir=tmp_path, web_dir=None))) as client:
        health = client.get("/api/health").json()
        schema = client.get("/openapi.json").json()["components"]["schemas"]["RunStatus"]
    statuses = health["statuses"]
    assert statuses["all"] == [s.value for s in RunStatus] == schema["enum"]
    assert set(statuses["active"]) == {"queued", "running"}
    assert set(statuses["terminal"]) == {"finished", "stopped", "failed", "interrupted"}
    assert statuses["live_fields"] == list(LIVE_FIELDS)
