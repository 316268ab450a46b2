"""/api/studies through TestClient with the lifespan running: create, inspect, table,
figures, cancel, resume, delete; refusals (422 naming the field), 404, 409, token."""

from __future__ import annotations

import csv
import io
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient

from server.app import create_app
from tests.support.app import NOTHING, app_settings, cached

UNKNOWN = "0" * 32
BASE = {"preset": "case3", "overrides": {"feature_source": "projection", "duration_s": 0.34}}


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(app_settings(tmp_path))) as c:
        yield c


def create(client: TestClient, **kw: Any) -> dict[str, Any]:
    body = {"name": "sweep", "base": BASE, **kw}
    r = client.post("/api/studies", json=body)
    assert r.status_code == 201, r.text
    out: dict[str, Any] = r.json()
    return out


def wait_ended(client: TestClient, study_id: str, timeout_s: float = 120.0) -> dict[str, Any]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        study: dict[str, Any] = client.get(f"/api/studies/{study_id}").json()
        if study["status"] not in ("queued", "running"):
            return study
        time.sleep(0.05)
    raise AssertionError(f"study {study_id} did not end within {timeout_s} s")


def test_the_study_flow(client: TestClient) -> None:
    created = create(client, grid={"alpha.1": [0.0, 2e-5], "gain": [0.05, 0.1]})
    assert created["n_runs"] == 4 and created["status"] in ("queued", "running")
    study_id = created["id"]
    study = wait_ended(client, study_id)
    assert study["status"] == "finished" and study["reason"] is None
    assert study["progress"]["finished"] == 4 and study["progress"]["pending"] == 0
    assert [s["path"] for s in study["swept"]] == ["alpha.1", "gain"]
    assert study["swept"][0]["unit"] == "deg²"
    assert [r["params"] for r in study["runs"]][1] == {"alpha.1": 0.0, "gain": 0.1}
    assert all(r["status"] == "finished" and r["summary"] for r in study["runs"])
    assert "joint_ranges.w1.max_excursion_deg" in study["metrics"]
    listed = client.get("/api/studies").json()["studies"]
    assert [s["id"] for s in listed] == [study_id]

    # its runs are ordinary runs
    run_id = study["runs"][3]["run_id"]
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["study_id"] == study_id and run["study_point"]["index"] == 3
    assert run["config"]["gain"] == 0.1 and run["config"]["alpha"][1] == 2e-5
    in_study = client.get("/api/runs", params={"study": study_id}).json()["runs"]
    assert len(in_study) == 4
    assert client.get(f"/api/runs/{run_id}/export?format=csv").status_code == 200

    # the table
    text = client.get(f"/api/studies/{study_id}/table?format=csv").text
    rows = list(csv.DictReader(io.StringIO(text)))
    assert len(rows) == 4
    header = text.splitlines()[0].split(",")
    assert header[:5] == ["index [-]", "point [-]", "repeat [-]", "alpha.1 [deg²]", "gain [-]"]
    assert "final_error_px [px]" in header and "motion_share.s2 [-]" in header
    assert rows[3]["run_id"] == run_id
    assert float(rows[3]["final_error_px [px]"]) == pytest.approx(run["summary"]["final_error_px"])
    js = client.get(f"/api/studies/{study_id}/table?format=json").json()
    assert js["columns"][3] == {
        "name": "alpha.1",
        "unit": "deg²",
        "kind": "parameter",
        "header": "alpha.1 [deg²]",
    }
    assert len(js["rows"]) == 4

    # the figures
    for name, query in (
        ("heatmap", {"metric": "motion_share.s2"}),
        ("lines", {"x": "gain", "y": "alpha.1", "agg": "max"}),
    ):
        r = client.get(f"/api/studies/{study_id}/figures/{name}.png", params=query)
        assert r.status_code == 200, r.text
        assert r.headers["content-type"] == "image/png"
        img = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
        assert img.shape == (600, 960, 3)
    bad = client.get(f"/api/studies/{study_id}/figures/heatmap.png", params={"metric": "nope"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "metric"]
    bad = client.get(f"/api/studies/{study_id}/figures/heatmap.png", params={"x": "rho"})
    assert bad.status_code == 422 and bad.json()["detail"][0]["loc"] == ["query", "x"]

    # resume of a finished study: nothing to do; cancel of an ended one: 409
    r = client.post(f"/api/studies/{study_id}/resume")
    assert r.status_code == 202 and r.json()["n_runs"] == 0
    r = client.post(f"/api/studies/{study_id}/cancel")
    assert r.status_code == 409 and r.json()["problem"] == "study_not_active"

    # delete, with its runs
    assert client.delete(f"/api/studies/{study_id}").status_code == 204
    assert client.get(f"/api/studies/{study_id}").status_code == 404
    assert client.get(f"/api/runs/{run_id}").status_code == 404


def test_cancel_then_resume(client: TestClient) -> None:
    long = {**BASE, "overrides": {"feature_source": "projection", "duration_s": 600.0}}
    created = create(client, base=long, grid={"gain": [0.05, 0.06, 0.07, 0.08]})
    study_id = created["id"]
    r = client.delete(f"/api/studies/{study_id}")
    assert r.status_code == 409 and r.json()["problem"] == "study_still_active"
    r = client.post(f"/api/studies/{study_id}/cancel")
    assert r.status_code == 202 and r.json()["status"] == "cancelled"
    study = client.get(f"/api/studies/{study_id}").json()
    # at most max_parallel + 1 (2 + 1) runs were handed to the manager before the cancel
    assert study["progress"]["pending"] >= 1
    assert {r["status"] for r in study["runs"]} <= {"stopped", "pending"}


@pytest.mark.parametrize(
    ("body", "loc", "needle"),
    [
        ({"grid": {"gain": [0.05, 7.0]}}, ["body", "grid", "gain"], "gain=7.0"),
        ({"grid": {"nonsense": [1]}}, ["body", "grid"], "unknown field 'nonsense'"),
        ({"grid": {"gain": [0.05] * 101, "rho": [0.5] * 100}}, ["body"], "10,100 runs"),
        ({"grid": {"duration_s": [1.0, 700.0]}}, ["body", "grid", "duration_s"], "limit"),
        ({"base": {"preset": "nope"}}, ["body", "base", "preset"], "unknown preset"),
        ({"grid": {"pace": ["realtime"]}}, ["body", "grid", "pace"], "fast"),
    ],
)
def test_refusals_name_the_field(
    client: TestClient, body: dict[str, Any], loc: list[str], needle: str
) -> None:
    r = client.post("/api/studies", json={"name": "bad", "base": BASE, **body})
    assert r.status_code == 422, r.text
    detail = r.json()["detail"]
    assert detail[0]["loc"] == loc, detail
    assert needle in detail[0]["msg"]
    assert client.get("/api/studies").json()["studies"] == []  # nothing was stored or run


def test_unknown_ids(client: TestClient) -> None:
    for method, path in (
        ("GET", f"/api/studies/{UNKNOWN}"),
        ("GET", f"/api/studies/{UNKNOWN}/table"),
        ("GET", f"/api/studies/{UNKNOWN}/figures/lines.png"),
        ("POST", f"/api/studies/{UNKNOWN}/cancel"),
        ("POST", f"/api/studies/{UNKNOWN}/resume"),
        ("DELETE", f"/api/studies/{UNKNOWN}"),
    ):
        r = client.request(method, path)
        assert r.status_code == 404, (method, path)
        assert r.json()["problem"] == "study_not_found"
    assert client.get("/api/studies/not-an-id").status_code == 422


def test_the_token_guards_every_change(tmp_path: Path) -> None:
    with TestClient(create_app(app_settings(tmp_path, token="s3cret"))) as c:
        body = {"name": "t", "base": BASE, "grid": {"gain": [0.05]}}
        assert c.post("/api/studies", json=body).status_code == 401
        for path in (f"/api/studies/{UNKNOWN}/cancel", f"/api/studies/{UNKNOWN}/resume"):
            assert c.post(path).status_code == 401
        assert c.delete(f"/api/studies/{UNKNOWN}").status_code == 401
        auth = {"Authorization": "Bearer s3cret"}
        r = c.post("/api/studies", json=body, headers=auth)
        assert r.status_code == 201
        assert c.get("/api/studies").status_code == 200  # reads stay open by default


def test_a_deleted_study_leaves_nothing_of_it_or_its_runs_in_the_caches(
    client: TestClient,
) -> None:
    study_id = create(client, grid={"gain": [0.05, 0.06]})["id"]
    run_ids = [r["run_id"] for r in wait_ended(client, study_id)["runs"]]
    assert len(run_ids) == 2
    for run_id in run_ids:
        figure = f"/api/runs/{run_id}/figures/error.png?width_px=640&height_px=400"
        assert client.get(figure).status_code == 200
        assert client.get(f"/api/runs/{run_id}").status_code == 200
        assert cached(client, run_id) == {"figure": True, "rows": True, "models": True}
    assert client.get(f"/api/studies/{study_id}/figures/lines.png").status_code == 200
    assert cached(client, study_id)["figure"]
    assert client.delete(f"/api/studies/{study_id}").status_code == 204
    for any_id in (study_id, *run_ids):
        assert cached(client, any_id) == NOTHING
    assert client.app.state.figures.cache.size_bytes == 0  # type: ignore[attr-defined]


def test_a_resume_leaves_nothing_of_the_runs_it_deleted_in_the_caches(client: TestClient) -> None:
    # a resume deletes the stopped runs it runs again: their cached figures and models go
    # with them, and the study's figures (drawn at its previous end) too
    long = {**BASE, "overrides": {"feature_source": "projection", "duration_s": 600.0}}
    study_id = create(client, base=long, grid={"gain": [0.05, 0.06]})["id"]
    deadline = time.monotonic() + 120.0
    while not (runs := client.get(f"/api/studies/{study_id}").json()["runs"]) or not all(
        r.get("run_id") for r in runs
    ):
        assert time.monotonic() < deadline, "the study's runs never started"
        time.sleep(0.05)
    assert client.post(f"/api/studies/{study_id}/cancel").status_code == 202
    run_id = runs[0]["run_id"]
    while client.get(f"/api/runs/{run_id}").json()["status"] != "stopped":
        assert time.monotonic() < deadline, "the run was never stopped"
        time.sleep(0.05)
    figure = f"/api/runs/{run_id}/figures/error.png?width_px=640&height_px=400"
    assert client.get(figure).status_code == 200  # drawn and cached (the run has ended)
    lines = client.get(f"/api/studies/{study_id}/figures/lines.png")
    assert lines.status_code == 200  # cached too (the study has ended)
    assert cached(client, run_id) == {"figure": True, "rows": True, "models": True}
    assert client.post(f"/api/studies/{study_id}/resume").status_code == 202
    assert cached(client, run_id) == NOTHING
    assert not cached(client, study_id)["figure"]
    assert client.app.state.figures.cache.size_bytes == 0  # type: ignore[attr-defined]
    assert client.get(f"/api/runs/{run_id}").status_code == 404  # replaced by a new run
    assert client.get(figure).status_code == 404  # and not served from the cache
    assert client.post(f"/api/studies/{study_id}/cancel").status_code == 202


def test_a_study_figure_drawn_across_a_resume_is_not_kept(client: TestClient) -> None:
    # the resume (and its drop of the study's figures) comes between the figure's look at
    # the study and its entry in the cache: the figure of before must not be kept
    long = {**BASE, "overrides": {"feature_source": "projection", "duration_s": 600.0}}
    study_id = create(client, base=long, grid={"gain": [0.05, 0.06]})["id"]
    assert client.post(f"/api/studies/{study_id}/cancel").status_code == 202
    wait_ended(client, study_id)
    cache = client.app.state.figures.cache  # type: ignore[attr-defined]
    studies = client.app.state.studies  # type: ignore[attr-defined]
    put = cache.put

    def resumed_first(key: Any, png: bytes, run_ids: frozenset[str]) -> None:
        studies.resume(study_id)  # the store's forget hook drops the study's figures
        put(key, png, run_ids)

    cache.put = resumed_first
    try:
        assert client.get(f"/api/studies/{study_id}/figures/lines.png").status_code == 200
    finally:
        cache.put = put
    assert cache.size_bytes == 0
    assert client.post(f"/api/studies/{study_id}/cancel").status_code == 202


def test_a_study_figure_drawn_before_a_resume_that_ended_is_not_kept(client: TestClient) -> None:
    # a resume that drops the study's figures, runs the missing points and ends, all between
    # the figure's table and its entry in the cache: the study is ended again at the check,
    # but with a new end, so the figure of before must not be kept
    long = {**BASE, "overrides": {"feature_source": "projection", "duration_s": 600.0}}
    study_id = create(client, base=long, grid={"gain": [0.05, 0.06]})["id"]
    assert client.post(f"/api/studies/{study_id}/cancel").status_code == 202
    ended_before = wait_ended(client, study_id)["ended_at"]
    cache = client.app.state.figures.cache  # type: ignore[attr-defined]
    studies = client.app.state.studies  # type: ignore[attr-defined]
    put = cache.put

    def resumed_and_ended_first(key: Any, png: bytes, run_ids: frozenset[str]) -> None:
        studies.resume(study_id)  # the store's forget hook drops the study's figures
        studies.cancel(study_id)  # its end (runs of 600 s: a cancel ends it at once)
        deadline = time.monotonic() + 120.0
        while studies.is_active(study_id) or studies.get(study_id).status.active:
            assert time.monotonic() < deadline, "the resumed study never ended"
            time.sleep(0.05)
        put(key, png, run_ids)

    cache.put = resumed_and_ended_first
    try:
        assert client.get(f"/api/studies/{study_id}/figures/lines.png").status_code == 200
    finally:
        cache.put = put
    assert studies.get(study_id).ended_at != ended_before  # ended again, after the resume
    assert cache.size_bytes == 0
    r = client.get(f"/api/studies/{study_id}/figures/lines.png")  # drawn again, now kept
    assert r.status_code == 200 and cache.size_bytes > 0


def test_a_study_figure_drawn_before_one_of_its_runs_was_deleted_is_not_kept(
    client: TestClient,
) -> None:
    # one of the study's runs is deleted between the figure's table and its entry in the
    # cache (the delete's forget found nothing to drop yet): the figure shows that run, so
    # it must not be kept, or it would be served after the run is gone
    study_id = create(client, grid={"gain": [0.05, 0.06]})["id"]
    run_ids = [r["run_id"] for r in wait_ended(client, study_id)["runs"]]
    cache = client.app.state.figures.cache  # type: ignore[attr-defined]
    manager = client.app.state.manager  # type: ignore[attr-defined]
    put = cache.put

    def deleted_first(key: Any, png: bytes, ids: frozenset[str]) -> None:
        manager.delete(run_ids[0])  # the store's forget hook: nothing of it cached yet
        put(key, png, ids)

    cache.put = deleted_first
    try:
        assert client.get(f"/api/studies/{study_id}/figures/lines.png").status_code == 200
    finally:
        cache.put = put
    assert client.get(f"/api/runs/{run_ids[0]}").status_code == 404
    assert study_id not in cache and cache.size_bytes == 0
    r = client.get(f"/api/studies/{study_id}/figures/lines.png")  # drawn again, now kept
    assert r.status_code == 200 and study_id in cache
