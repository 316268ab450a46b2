"""/api/runs through TestClient with the lifespan running: create, inspect, change, stop, export."""

from __future__ import annotations

import io
import json
import sqlite3
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import pytest
from fastapi.testclient import TestClient
from pydantic import TypeAdapter

from server.api.schemas import RunDetail, RunList
from server.app import create_app
from server.cli import main as cli_main
from server.export import to_csv_bytes
from server.settings import Settings
from server.sim.columns import sample_columns
from server.sim.config import preset
from tests.support.app import NOTHING, app_settings, cached
from tests.support.live_server import wait_ended, wait_for

FAST = {"feature_source": "projection", "pace": "fast"}
UNKNOWN = "0" * 32
BAD_SINE = {"kind": "sine", "amplitude_px": [5.0], "period_s": -1.0}
TIMEOUT_S = 120.0
"""The safety timeout of the waits for a run's end: only a hang reaches it."""


def settings(tmp_path: Path, **kw: Any) -> Settings:
    """The API tests' settings with a queue of two runs."""
    return app_settings(tmp_path, **({"max_queue": 2} | kw))


@pytest.fixture
def client(tmp_path: Path) -> Iterator[TestClient]:
    with TestClient(create_app(settings(tmp_path))) as c:
        yield c


def start(client: TestClient, duration_s: float = 1.0, **overrides: Any) -> str:
    body = {"preset": "case3", "overrides": FAST | {"duration_s": duration_s} | overrides}
    r = client.post("/api/runs", json=body)
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def test_a_preset_run_finishes_and_its_csv_equals_the_clis(
    client: TestClient, tmp_path: Path
) -> None:
    r = client.post("/api/runs", json={"preset": "case3", "overrides": FAST | {"duration_s": 1}})
    assert r.status_code == 201
    run_id = r.json()["id"]
    assert r.headers["location"] == f"/api/runs/{run_id}"
    # as the store has it when the answer is made: a 29-cycle run may be over already
    assert r.json()["status"] in {"queued", "running", "finished"}
    run = wait_ended(client, run_id, TIMEOUT_S)
    config = preset("case3", FAST | {"duration_s": 1})
    assert run["status"] == "finished" and run["reason"] is None
    assert run["columns"] == sample_columns(config)
    assert run["units"]["t_s"] == "s" and run["units"]["theta_1_deg"] == "deg"
    assert run["n_samples"] == config.n_cycles and run["preset"] == "case3"
    assert run["config"] == json.loads(config.model_dump_json())
    assert run["summary"]["n_samples"] == config.n_cycles and run["live"] is None
    api_csv = client.get(f"/api/runs/{run_id}/export", params={"format": "csv"})
    assert api_csv.status_code == 200
    assert api_csv.headers["content-type"].startswith("text/csv")
    assert "attachment" in api_csv.headers["content-disposition"]
    out = tmp_path / "cli" / "run.csv"
    sets = ['feature_source="projection"', "duration_s=1"]
    argv = ["run", "--preset", "case3", "--quiet", "--out", str(out)]
    assert cli_main(argv + [a for s in sets for a in ("--set", s)]) == 0
    assert api_csv.content == out.read_bytes()  # same columns, same rows, same format


def test_samples_pages_follow_the_csv_columns(client: TestClient) -> None:
    run_id = start(client, 1.0)
    wait_ended(client, run_id, TIMEOUT_S)
    page = client.get(f"/api/runs/{run_id}/samples", params={"offset": 5, "limit": 10}).json()
    assert page["offset"] == 5 and page["total"] == 29 and len(page["rows"]) == 10
    assert page["units"]["Jhat_1_2"] == "px/deg"
    k = page["columns"].index("k")
    assert [row[k] for row in page["rows"]] == list(range(5, 15))
    everything = client.get(f"/api/runs/{run_id}/samples", params={"limit": 10000}).json()
    csv = to_csv_bytes(everything["columns"], np.array(everything["rows"], dtype=float))
    assert csv == client.get(f"/api/runs/{run_id}/export").content
    past = client.get(f"/api/runs/{run_id}/samples", params={"offset": 1000}).json()
    assert past["rows"] == [] and past["total"] == 29


def test_json_and_npz_exports_carry_config_events_and_summary(client: TestClient) -> None:
    run_id = start(client, 0.5)
    wait_ended(client, run_id, TIMEOUT_S)
    doc = client.get(f"/api/runs/{run_id}/export", params={"format": "json"}).json()
    assert doc["id"] == run_id and doc["status"] == "finished"
    assert doc["config"]["duration_s"] == 0.5 and doc["summary"]["n_samples"] == 15
    assert len(doc["samples"]["k"]) == 15 and doc["units"]["tau_1_Nm"] == "N·m"
    npz = client.get(f"/api/runs/{run_id}/export", params={"format": "npz"})
    with np.load(io.BytesIO(npz.content), allow_pickle=False) as data:
        np.testing.assert_array_equal(data["k"], np.arange(15))
        assert json.loads(str(data["meta_json"]))["id"] == run_id
    assert client.get(f"/api/runs/{run_id}/export", params={"format": "xml"}).status_code == 422
    # JSON/NPZ keep a core busy: only MAX_BUILT_EXPORTS at once, then 429 (CSV still goes)
    from server.api.routes import runs as runs_route

    held = [runs_route._BUILT_EXPORTS.acquire(blocking=False) for _ in range(2)]
    try:
        assert all(held)
        busy = client.get(f"/api/runs/{run_id}/export", params={"format": "json"})
        assert busy.status_code == 429 and "csv" in busy.json()["detail"]
        csv_ok = client.get(f"/api/runs/{run_id}/export", params={"format": "csv"})
        assert csv_ok.status_code == 200
    finally:
        for _ in held:
            runs_route._BUILT_EXPORTS.release()
    assert client.get(f"/api/runs/{run_id}/export", params={"format": "json"}).status_code == 200


@pytest.mark.parametrize(
    ("body", "loc"),
    [
        ({"preset": "case9"}, ["body", "preset"]),
        ({"preset": "case3", "overrides": {"gain": -1}}, ["body", "overrides", "gain"]),
        ({"preset": "case3", "overrides": {"nonsense": 1}}, ["body", "overrides", "nonsense"]),
        ({"preset": "case3", "overrides": {"J0": [[1.0]]}}, ["body", "overrides", "J0"]),
        (
            {"preset": "case3", "overrides": {"duration_s": 900}},
            ["body", "overrides", "duration_s"],
        ),
        ({"config": {"alpha": [1, 2]}}, ["body", "config", "alpha"]),
        ({"config": {"duration_s": 900.0}}, ["body", "config", "duration_s"]),
        ({"config": {"pace": "slow"}}, ["body", "config", "pace"]),
        ({"preset": "case3", "config": {}}, ["body"]),
        ({}, ["body"]),
        # the location the client typed, without the union tag pydantic inserts ("sine")
        (
            {"preset": "case3", "overrides": {"target": {"schedule": BAD_SINE}}},
            ["body", "overrides", "target", "schedule", "period_s"],
        ),
        (
            {"config": {"target": {"schedule": BAD_SINE}}},
            ["body", "config", "target", "schedule", "period_s"],
        ),
    ],
)
def test_invalid_runs_are_refused_with_422_naming_the_field(
    client: TestClient, body: dict[str, Any], loc: list[str]
) -> None:
    r = client.post("/api/runs", json=body)
    assert r.status_code == 422, r.text
    assert r.json()["detail"][0]["loc"][: len(loc)] == loc
    assert client.get("/api/runs").json()["runs"] == []


def test_unknown_ids_are_404_and_malformed_ids_422(client: TestClient) -> None:
    for method, path in [
        ("GET", ""),
        ("GET", "/samples"),
        ("GET", "/export"),
        ("GET", "/camera.png"),
        ("POST", "/stop"),
        ("POST", "/pause"),
        ("DELETE", ""),
    ]:
        r = client.request(method, f"/api/runs/{UNKNOWN}{path}")
        assert r.status_code == 404, (method, path)
        assert UNKNOWN in r.json()["detail"]
    assert client.patch(f"/api/runs/{UNKNOWN}/params", json={"gain": 0.1}).status_code == 404
    for bad in ["..%2F..%2Fetc", "ABC", "0" * 31, "0" * 32 + "x"]:
        assert client.get(f"/api/runs/{bad}").status_code in {404, 422}


def test_live_changes_pause_resume_and_stop_are_recorded_in_order(client: TestClient) -> None:
    run_id = start(client, 300.0)
    assert client.post(f"/api/runs/{run_id}/pause").status_code == 202
    r = client.patch(f"/api/runs/{run_id}/params", json={"gain": 0.1, "strict_limits": True})
    assert r.status_code == 200, r.text
    assert r.json()["changes"] == {"gain": 0.1, "strict_limits": True}
    assert r.json()["config"]["gain"] == 0.1
    target = {"schedule": {"kind": "constant", "offset_px": [10.0]}}
    assert client.patch(f"/api/runs/{run_id}/params", json={"target": target}).status_code == 200
    run = client.get(f"/api/runs/{run_id}").json()
    assert run["status"] == "running" and run["live"]["config"]["gain"] == 0.1
    assert client.post(f"/api/runs/{run_id}/resume").status_code == 202
    r = client.post(f"/api/runs/{run_id}/stop")
    assert r.status_code == 202 and r.json()["status"] in {"running", "stopped"}
    run = wait_ended(client, run_id, TIMEOUT_S)
    assert (run["status"], run["reason"]) == ("stopped", "stopped by request")
    events = [(e["kind"], e["payload"]) for e in run["events"]]
    assert events == [
        ("pause", {}),
        ("set", {"gain": 0.1, "strict_limits": True}),
        ("set", {"target": {"reference": "initial", "schedule": target["schedule"]}}),
        ("resume", {}),
        ("stop", {}),
    ]
    assert [e["seq"] for e in run["events"]] == [0, 1, 2, 3, 4]
    assert all(e["t_s"] >= 0 for e in run["events"])


def test_invalid_live_changes_are_422_and_change_nothing(client: TestClient) -> None:
    run_id = start(client, 300.0)
    cases = [
        ({"gain": 0}, ["body", "gain"]),
        ({"duration_s": 1.0}, ["body", "duration_s"]),
        ({"alpha": [1, 2]}, ["body", "alpha"]),
        ({"joint_ranges_deg": {"s1": [0, 1]}}, ["body", "joint_ranges_deg"]),
        ({"joint_ranges_deg": {"w1": [5, 1]}}, ["body", "joint_ranges_deg"]),
        ({}, ["body"]),
    ]
    for body, loc in cases:
        r = client.patch(f"/api/runs/{run_id}/params", json=body)
        assert r.status_code == 422, (body, r.text)
        assert r.json()["detail"][0]["loc"][: len(loc)] == loc, (body, r.json())
    # non-finite numbers (not JSON, but what Python and JS clients send) are 422, not 500
    for raw, loc in [
        ('{"gain": NaN}', ["body", "gain"]),
        ('{"gain": 1e999}', ["body", "gain"]),
        ('{"alpha": [1, 0, Infinity]}', ["body", "alpha", 2]),
        (
            '{"target": {"schedule": {"kind": "sine", "amplitude_px": [5],'
            ' "offset_px": [1, 2], "period_s": 1}}}',
            ["body", "target"],
        ),
    ]:
        r = client.patch(
            f"/api/runs/{run_id}/params",
            content=raw,
            headers={"content-type": "application/json"},
        )
        assert r.status_code == 422, (raw, r.text)
        assert r.json()["detail"][0]["loc"][: len(loc)] == loc, (raw, r.json())
    assert client.get(f"/api/runs/{run_id}").json()["status"] == "running"
    client.post(f"/api/runs/{run_id}/stop")
    run = wait_ended(client, run_id, TIMEOUT_S)
    assert [e["kind"] for e in run["events"]] == ["stop"]


def test_wrong_states_are_409(client: TestClient) -> None:
    run_id = start(client, 300.0)
    r = client.delete(f"/api/runs/{run_id}")
    assert r.status_code == 409 and "still active" in r.json()["detail"]
    assert r.json()["problem"] == "run_still_active"
    r = client.post(f"/api/runs/{run_id}/resume")
    assert r.status_code == 409 and r.json()["problem"] == "run_not_paused"
    assert client.post(f"/api/runs/{run_id}/pause").status_code == 202
    r = client.post(f"/api/runs/{run_id}/pause")  # twice: refused, no second event
    assert r.status_code == 409
    assert (r.json()["problem"], r.json()["status"]) == ("run_already_paused", "running")
    client.post(f"/api/runs/{run_id}/stop")
    wait_ended(client, run_id, TIMEOUT_S)
    for method, path, body in [
        ("PATCH", "/params", {"gain": 0.1}),
        ("POST", "/stop", None),
        ("POST", "/pause", None),
        ("POST", "/resume", None),
        ("GET", "/camera.png", None),
    ]:
        r = client.request(method, f"/api/runs/{run_id}{path}", json=body)
        assert r.status_code == 409, (method, path, r.text)
        assert "stopped" in r.json()["detail"]
    assert [e["kind"] for e in client.get(f"/api/runs/{run_id}").json()["events"]] == [
        "pause",
        "stop",
    ]
    r = client.post(f"/api/runs/{run_id}/pause")
    assert (r.json()["problem"], r.json()["status"]) == ("run_not_running", "stopped")
    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    r = client.delete(f"/api/runs/{run_id}")
    assert r.status_code == 404 and r.json()["problem"] == "run_not_found"
    assert client.get(f"/api/runs/{run_id}").status_code == 404


def test_a_full_queue_is_429_and_queued_runs_stop_at_once(tmp_path: Path) -> None:
    with TestClient(create_app(settings(tmp_path, max_parallel=1, max_queue=1))) as client:
        first = start(client, 300.0)
        second = start(client, 1.0)
        assert client.get(f"/api/runs/{second}").json()["status"] == "queued"
        r = client.get(f"/api/runs/{second}/export")
        assert r.status_code == 409 and "no samples" in r.json()["detail"]
        r = client.post("/api/runs", json={"preset": "case1", "overrides": FAST})
        assert r.status_code == 429 and "queue is full" in r.json()["detail"]
        assert r.json()["problem"] == "queue_full"
        r = client.post(f"/api/runs/{second}/stop")
        assert r.status_code == 202 and r.json()["status"] == "stopped"
        queued = client.get("/api/runs", params={"status": "queued"}).json()["runs"]
        assert queued == []
        assert client.get("/api/health").json()["running"] == 1
        client.post(f"/api/runs/{first}/stop")
        wait_ended(client, first, TIMEOUT_S)


def test_a_realtime_run_queued_behind_the_live_one_says_what_it_waits_for(
    client: TestClient,
) -> None:
    live = start(client, 300.0, pace="realtime")
    wait_for(lambda: client.get(f"/api/runs/{live}").json()["status"] == "running", TIMEOUT_S)
    second = start(client, 300.0, pace="realtime")
    detail = client.get(f"/api/runs/{second}").json()
    assert detail["status"] == "queued"
    assert detail["reason"] == f"waits for the live run {live[:8]} to end"
    listed = {r["id"]: r for r in client.get("/api/runs").json()["runs"]}
    assert listed[second]["reason"] == detail["reason"]
    client.post(f"/api/runs/{live}/stop")
    wait_for(lambda: client.get(f"/api/runs/{second}").json()["status"] != "queued", TIMEOUT_S)
    assert client.get(f"/api/runs/{second}").json()["reason"] is None  # cleared once it runs
    client.post(f"/api/runs/{second}/stop")
    wait_ended(client, second, TIMEOUT_S)


def test_runs_are_listed_newest_first_and_filtered(client: TestClient) -> None:
    ids = [start(client, 0.2) for _ in range(3)]
    for run_id in ids:
        wait_ended(client, run_id, TIMEOUT_S)
    listed = client.get("/api/runs").json()
    assert [r["id"] for r in listed["runs"]] == ids[::-1]
    assert (
        client.get("/api/runs", params={"status": "finished", "limit": 2}).json()["runs"]
        == (listed["runs"][:2])
    )
    assert client.get("/api/runs", params={"status": "failed"}).json()["runs"] == []
    assert client.get("/api/runs", params={"status": "bogus"}).status_code == 422
    assert client.get("/api/runs", params={"limit": 0}).status_code == 422


def test_camera_png_shows_the_live_hand_image(client: TestClient) -> None:
    run_id = start(client, 300.0, feature_source="vision")

    def image() -> Any:
        r = client.get(f"/api/runs/{run_id}/camera.png")
        if r.status_code == 409:
            assert "no image yet" in r.json()["detail"]
            return None
        return r

    r = wait_for(image, TIMEOUT_S, "the first hand image")
    assert r.status_code == 200 and r.headers["content-type"] == "image/png"
    image = cv2.imdecode(np.frombuffer(r.content, np.uint8), cv2.IMREAD_COLOR)
    assert image is not None and image.shape == (240, 320, 3)
    client.post(f"/api/runs/{run_id}/stop")
    wait_ended(client, run_id, TIMEOUT_S)
    projection = start(client, 300.0)
    r = client.get(f"/api/runs/{projection}/camera.png")
    assert r.status_code == 409 and "projection" in r.json()["detail"]
    client.post(f"/api/runs/{projection}/stop")
    wait_ended(client, projection, TIMEOUT_S)


def test_a_failing_run_ends_failed_with_its_reason_and_data(client: TestClient) -> None:
    # the target is far outside the image: the marker leaves the view, the target is lost
    target = {"schedule": {"kind": "constant", "offset_px": [400.0]}}
    run_id = start(client, 60.0, target=target)
    run = wait_ended(client, run_id, TIMEOUT_S)
    assert run["status"] == "failed" and "target lost" in run["reason"]
    assert run["n_samples"] > 0
    assert client.get(f"/api/runs/{run_id}/export").text.count("\n") == run["n_samples"] + 1
    assert client.get("/api/health").json()["status"] == "ok"


def test_a_run_stored_under_an_older_schema_still_lists(client: TestClient) -> None:
    store = client.app.state.store  # type: ignore[attr-defined]
    old = preset("case2").model_dump(mode="json") | {"gain": 5.0}  # K ≤ 2 came later
    run_id = store.create_run(old, preset="case2", status="running")
    store.finish_run(run_id, "finished")
    listed = client.get("/api/runs")
    assert listed.status_code == 200
    entry = next(r for r in listed.json()["runs"] if r["id"] == run_id)
    assert entry["config"]["gain"] == 5.0
    detail = client.get(f"/api/runs/{run_id}")
    assert detail.status_code == 200 and detail.json()["config"]["gain"] == 5.0


def _canonical(model: Any, body: bytes) -> bytes:
    """The body FastAPI's ``response_model`` path makes from the same content."""
    adapter = TypeAdapter(model)
    return adapter.dump_json(adapter.validate_json(body), by_alias=True)


def test_run_bodies_are_the_response_models_bodies(client: TestClient) -> None:
    # GET /api/runs and /api/runs/{id} assemble their bodies from models validated once
    # (not per request): byte for byte what the declared response_model gives, while the
    # run is live (events, live config), once it ended (summary) and for an old schema
    run_id = start(client, 300.0)
    assert client.patch(f"/api/runs/{run_id}/params", json={"gain": 0.1}).status_code == 200
    store = client.app.state.store  # type: ignore[attr-defined]
    old = preset("case2").model_dump(mode="json") | {"gain": 5.0}  # no longer validates
    store.finish_run(store.create_run(old, preset="case2", status="running"), "finished")
    live = wait_for(  # the 'set' event is stored once the run applied it
        lambda: (r := client.get(f"/api/runs/{run_id}")).json()["events"] and r,
        TIMEOUT_S,
        "the change to be recorded",
    )
    assert live.json()["live"]["config"]["gain"] == 0.1
    assert live.content == _canonical(RunDetail, live.content)
    assert client.post(f"/api/runs/{run_id}/stop").status_code == 202
    ended = wait_ended(client, run_id, TIMEOUT_S)
    assert ended["summary"] is not None and ended["live"] is None
    for path, model in (
        (f"/api/runs/{run_id}", RunDetail),
        ("/api/runs", RunList),
        ("/api/runs?status=finished", RunList),
    ):
        r = client.get(path)
        assert r.status_code == 200 and r.headers["content-type"] == "application/json"
        assert r.content == _canonical(model, r.content)
    listed = client.get("/api/runs").json()["runs"]
    assert {r["id"] for r in listed} >= {run_id} and len(listed) == 2


def _cache_both(client: TestClient, run_id: str) -> None:
    """Draw a figure of the ended run and read it: every cache holds it."""
    figure = f"/api/runs/{run_id}/figures/error.png?width_px=640&height_px=400"
    assert client.get(figure).status_code == 200
    assert client.get(f"/api/runs/{run_id}").status_code == 200
    assert cached(client, run_id) == {"figure": True, "rows": True, "models": True}


def test_a_list_body_is_the_one_the_records_give_from_a_cold_and_a_warm_cache(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # GET /api/runs reads a listed run's config and summary from the cache of validated
    # models without decoding its stored JSON: the body stays byte for byte the one the
    # response model makes from the records validated in full
    from server.api.routes import runs as runs_routes
    from server.api.schemas import RunInfo

    ended = start(client)
    wait_ended(client, ended, TIMEOUT_S)
    store = client.app.state.store  # type: ignore[attr-defined]
    old = preset("case2").model_dump(mode="json") | {"gain": 5.0}  # no longer validates
    store.finish_run(store.create_run(old, preset="case2", status="running"), "stopped", "x")
    point = {"index": 1, "point": 0, "repeat": 0, "seed": 3, "params": {"gain": 0.1}}
    config = preset("case3", {"gain": 0.1}).model_dump(mode="json")
    store.create_run(config, study_id="ab" * 16, study_point=point)  # queued, never started
    monkeypatch.setattr(runs_routes, "_MODELS", runs_routes._StoredModels())  # cold
    records = store.list_runs(limit=3)
    fields = ("id", "preset", "status", "created_at", "started_at", "ended_at", "reason")
    expected = RunList(
        runs=[
            RunInfo(
                **{f: getattr(r, f) for f in fields},
                n_samples=r.n_samples,
                config=r.config,
                summary=r.summary,
                study_id=r.study_id,
                study_point=r.study_point,
            )
            for r in records
        ],
        offset=0,
        limit=3,
    )
    body = TypeAdapter(RunList).dump_json(expected, by_alias=True)
    cold = client.get("/api/runs", params={"limit": 3})
    assert all(r.id in runs_routes._MODELS for r in records)
    listed, list_runs = [], store.list_runs

    def spy(*args: Any, **kwargs: Any) -> Any:
        listed.extend(list_runs(*args, **kwargs))
        return listed

    monkeypatch.setattr(store, "list_runs", spy)
    warm = client.get("/api/runs", params={"limit": 3})
    assert cold.content == warm.content == body
    assert len(listed) == 3  # none of their stored JSON was decoded: the cache had it
    assert not any({"config", "summary"} & vars(r).keys() for r in listed)
    queued, stored_old, finished = expected.runs  # newest first
    assert queued.summary is None and queued.study_point == point
    assert isinstance(stored_old.config, dict) and finished.summary is not None


def test_a_delete_cut_short_leaves_nothing_of_the_run_in_the_caches(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the first write of a delete hides the run from every read; if the rest of it then
    # fails (the next start-up finishes it), the run's cached figures must not outlive it
    with TestClient(create_app(settings(tmp_path)), raise_server_exceptions=False) as c:
        run_id = start(c)
        wait_ended(c, run_id, TIMEOUT_S)
        figure = f"/api/runs/{run_id}/figures/error.png?width_px=640&height_px=400"
        _cache_both(c, run_id)
        store = c.app.state.store  # type: ignore[attr-defined]

        def purge(run_id: str) -> None:
            raise sqlite3.OperationalError("disk I/O error")

        monkeypatch.setattr(store, "_purge", purge)
        assert c.delete(f"/api/runs/{run_id}").status_code >= 500
        assert cached(c, run_id) == NOTHING
        assert c.get(f"/api/runs/{run_id}").status_code == 404  # marked deleting: hidden
        assert c.get(figure).status_code == 404  # not served from the cache either


def test_a_run_being_deleted_has_no_figure_in_the_cache(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # from the delete's first write on the run is hidden, while its samples go in chunks
    # (seconds for a long run): its cached figures must be gone by then, not only after
    run_id = start(client)
    wait_ended(client, run_id, TIMEOUT_S)
    figure = f"/api/runs/{run_id}/figures/error.png?width_px=640&height_px=400"
    _cache_both(client, run_id)
    store = client.app.state.store  # type: ignore[attr-defined]
    purge, cached_meanwhile = store._purge, []

    def watched(run_id: str) -> None:
        cached_meanwhile.append(cached(client, run_id))
        purge(run_id)

    monkeypatch.setattr(store, "_purge", watched)
    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    assert cached_meanwhile == [NOTHING]
    assert cached(client, run_id) == NOTHING
    assert client.get(figure).status_code == 404


def test_a_delete_the_next_start_up_finishes_leaves_nothing_in_the_caches(
    tmp_path: Path,
) -> None:
    # a crash (kill -9) after a delete's first write: the next opening of the store
    # finishes the delete, and this process's caches of the run (the validated models
    # outlive an app) must not outlive it
    with TestClient(create_app(settings(tmp_path))) as c:
        run_id = start(c)
        wait_ended(c, run_id, TIMEOUT_S)
        _cache_both(c, run_id)
    with sqlite3.connect(settings(tmp_path).db_path) as db:  # what the crashed delete wrote
        db.execute("UPDATE runs SET deleting_at = '2025-01-01T00:00:00.000000Z'")
    with TestClient(create_app(settings(tmp_path))) as c:
        assert cached(c, run_id) == NOTHING
        assert c.get(f"/api/runs/{run_id}").status_code == 404


def test_models_read_before_their_run_was_deleted_are_not_kept(
    client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    # a GET reads the run, then a delete hides it and forgets it, then the GET validates
    # the models it read and would cache them: they must not be kept (they would outlive
    # the run; a bounded leak, but one a soak of GETs beside deletes grows)
    from server.api.routes import runs as runs_routes

    store = client.app.state.store  # type: ignore[attr-defined]
    run_id = store.create_run(preset("case3").model_dump(mode="json"), status="running")
    store.finish_run(run_id, "finished")
    validate = runs_routes._stored_config

    def deleted_meanwhile(rec: Any) -> Any:
        if rec.id == run_id:
            assert store.delete_run(run_id)
        return validate(rec)

    monkeypatch.setattr(runs_routes, "_stored_config", deleted_meanwhile)
    assert client.get(f"/api/runs/{run_id}").status_code == 200  # read before the delete
    assert cached(client, run_id) == NOTHING
    monkeypatch.setattr(runs_routes, "_stored_config", validate)
    assert client.get(f"/api/runs/{run_id}").status_code == 404


def test_a_deleted_run_leaves_nothing_in_the_caches(client: TestClient) -> None:
    # the per-process caches are bounded, but a deleted run's entries must go with it (a
    # soak of create-and-delete would otherwise grow them)
    run_id = start(client)
    wait_ended(client, run_id, TIMEOUT_S)
    _cache_both(client, run_id)
    assert client.delete(f"/api/runs/{run_id}").status_code == 204
    assert cached(client, run_id) == NOTHING
