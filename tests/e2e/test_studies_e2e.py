"""Studies against a real ``pa10-servo serve``: the REST flow with httpx, and a server
killed mid-study (kill -9), restarted on the same data, the study resumed."""

from __future__ import annotations

import csv
import io
import json
import subprocess
import sys
from pathlib import Path
from typing import Any

import httpx
import pytest

from tests.support.live_server import ROOT, Server, wait_for

pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("studies-e2e")]

BASE = {"preset": "case3", "overrides": {"feature_source": "projection", "duration_s": 0.68}}
ACTIVE = {"queued", "running"}


def study(client: httpx.Client, study_id: str) -> dict[str, Any]:
    r = client.get(f"/api/studies/{study_id}")
    r.raise_for_status()
    out: dict[str, Any] = r.json()
    return out


def test_the_rest_flow_on_a_real_server(tmp_path: Path) -> None:
    srv = Server(tmp_path / "data")
    try:
        with httpx.Client(base_url=srv.url, timeout=30.0) as c:
            body = {
                "name": "alpha2-x-gain",
                "base": BASE,
                "grid": {"alpha": [[0, 2e-6, 1], [0, 2e-4, 1]], "gain": [0.05, 0.1]},
            }
            r = c.post("/api/studies", json=body)
            assert r.status_code == 201, r.text
            assert r.headers["location"] == f"/api/studies/{r.json()['id']}"
            study_id, n = r.json()["id"], r.json()["n_runs"]
            assert n == 4
            done = wait_for(
                lambda: (s := study(c, study_id))["status"] not in ACTIVE and s,
                240.0,
                "the study to end",
            )
            assert done["status"] == "finished" and done["progress"]["finished"] == 4
            table = c.get(f"/api/studies/{study_id}/table", params={"format": "csv"})
            rows = list(csv.DictReader(io.StringIO(table.text)))
            assert [r["alpha [-, deg², -]"] for r in rows] == ["[0,2e-06,1]"] * 2 + [
                "[0,0.0002,1]"
            ] * 2
            png = c.get(
                f"/api/studies/{study_id}/figures/heatmap.png",
                params={"metric": "joint_ranges.w1.max_excursion_deg"},
            )
            assert png.status_code == 200 and png.content[:8] == b"\x89PNG\r\n\x1a\n"
            runs = c.get("/api/runs", params={"study": study_id}).json()["runs"]
            assert len(runs) == 4 and all(r["study_id"] == study_id for r in runs)
            refused = c.post("/api/studies", json={**body, "grid": {"gain": [0.05, 9.0]}})
            assert refused.status_code == 422
            assert refused.json()["detail"][0]["loc"] == ["body", "grid", "gain"]
            assert c.delete(f"/api/studies/{study_id}").status_code == 204
            assert c.get("/api/runs", params={"study": study_id}).json()["runs"] == []
        # the shipped script drives a study over REST and fetches its table and figures
        spec = tmp_path / "spec.json"
        figures = [{"name": "heatmap", "metric": "motion_share.s2", "x": "gain", "y": "rho"}]
        spec.write_text(
            json.dumps(
                {
                    "name": "driven",
                    "base": BASE,
                    "grid": {"gain": [0.05, 0.1], "rho": [0.5, 1.0]},
                    "figures": figures,
                }
            ),
            encoding="utf-8",
        )
        out = tmp_path / "driven"
        script = ROOT / "examples" / "studies" / "drive_study.py"
        argv = [sys.executable, str(script), str(spec), "--url", srv.url, "--out", str(out)]
        done = subprocess.run(argv, capture_output=True, text=True, timeout=600, check=False)
        assert done.returncode == 0, done.stderr
        line = json.loads(done.stdout.strip().splitlines()[-1])
        assert line["status"] == "finished" and line["n_runs"] == 4
        assert sorted(p.name for p in out.iterdir()) == [
            "00-heatmap-motion_share.s2.png",
            "table.csv",
            "table.json",
        ]
        assert len((out / "table.csv").read_text(encoding="utf-8").splitlines()) == 5
    finally:
        srv.kill()


def test_a_server_killed_mid_study_then_resume(tmp_path: Path) -> None:
    data = tmp_path / "data"
    srv = Server(data, None, env={"PA10_SERVO_MAX_PARALLEL": "1"})
    body = {"name": "restart", "base": BASE, "grid": {"gain": [0.03, 0.04, 0.05, 0.06, 0.07, 0.08]}}
    try:
        with httpx.Client(base_url=srv.url, timeout=30.0) as c:
            created = c.post("/api/studies", json=body).json()
            study_id, n = created["id"], created["n_runs"]
            wait_for(
                lambda: study(c, study_id)["progress"]["finished"] >= 2, 240.0, "two finished runs"
            )
    finally:
        srv.kill()  # kill -9: no clean shutdown
    srv = Server(data, None, env={"PA10_SERVO_MAX_PARALLEL": "1"})
    try:
        with httpx.Client(base_url=srv.url, timeout=30.0) as c:
            before = study(c, study_id)
            assert before["status"] == "interrupted"
            kept = {r["index"]: r for r in before["runs"] if r["status"] == "finished"}
            assert 2 <= len(kept) < n
            r = c.post(f"/api/studies/{study_id}/resume")
            assert r.status_code == 202, r.text
            assert r.json()["n_runs"] == n - len(kept)
            after = wait_for(
                lambda: (s := study(c, study_id))["status"] not in ACTIVE and s,
                240.0,
                "the resumed study",
            )
            assert after["status"] == "finished"
            assert [r["status"] for r in after["runs"]] == ["finished"] * n
            for index, run in kept.items():  # every finished run intact, not run again
                again = after["runs"][index]
                assert again["run_id"] == run["run_id"]
                assert again["summary"] == run["summary"]
            listed = c.get("/api/runs", params={"study": study_id}).json()["runs"]
            assert len(listed) == n  # the interrupted partial run was replaced
    finally:
        srv.kill()
