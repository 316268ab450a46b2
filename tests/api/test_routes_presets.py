"""GET /api/presets: the paper's three cases with full configurations."""

from __future__ import annotations

import json
from pathlib import Path

from fastapi.testclient import TestClient

from server.app import create_app
from server.settings import Settings
from server.sim.config import PRESETS


def test_presets_list_name_description_and_full_config(tmp_path: Path) -> None:
    with TestClient(create_app(Settings(data_dir=tmp_path, web_dir=None))) as client:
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
        one = client.get("/api/presets/case2").json()
        assert one["config"]["alpha"] == [0.0, 0.0, 1.0]
        r = client.get("/api/presets/case9")
        assert r.status_code == 404 and "case1, case2, case3" in r.json()["detail"]
