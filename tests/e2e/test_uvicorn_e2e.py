"""Against a real ``pa10-servo serve`` (uvicorn) on a free loopback port.

Start a run, change its gain, stop it, download the CSV; concurrent clients;
SIGKILL mid-run and restart (runs ``interrupted``, data intact); a run deleted as soon as
its end can be read (before the manager has let go of it); the httpx example script.
"""

from __future__ import annotations

import csv
import io
import random
import signal
import sqlite3
import subprocess
import sys
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.sim.columns import sample_columns
from server.sim.config import preset
from tests.support.live_server import ROOT, Server, wait_ended, wait_for

FAST = {"feature_source": "projection", "pace": "fast"}

pytestmark = pytest.mark.slow


@pytest.fixture
def server(tmp_path: Path) -> Iterator[Server]:
    srv = Server(tmp_path / "data")
    yield srv
    if srv.proc.poll() is None:
        assert srv.terminate() == 0


def test_start_change_gain_stop_and_download_the_csv(server: Server) -> None:
    overrides: dict[str, object] = FAST | {"duration_s": 600.0}
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        created = client.post("/api/runs", json={"preset": "case3", "overrides": overrides})
        assert created.status_code == 201
        run_id = created.json()["id"]
        patched = client.patch(f"/api/runs/{run_id}/params", json={"gain": 0.1})
        assert patched.status_code == 200 and patched.json()["config"]["gain"] == 0.1
        wait_for(  # some cycles stored before the stop, however busy the machine
            lambda: client.get(f"/api/runs/{run_id}").json()["n_samples"] > 0, 120.0, "samples"
        )
        assert client.post(f"/api/runs/{run_id}/stop").status_code == 202
        run = wait_ended(client, run_id)
        assert (run["status"], run["reason"]) == ("stopped", "stopped by request")
        assert [e["kind"] for e in run["events"]] == ["set", "stop"]
        assert run["events"][0]["payload"] == {"gain": 0.1}
        with client.stream("GET", f"/api/runs/{run_id}/export?format=csv") as resp:
            assert resp.status_code == 200
            text = b"".join(resp.iter_bytes()).decode()
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0] == sample_columns(preset("case3", overrides))
    assert len(rows) - 1 == run["n_samples"] > 0
    assert [int(r[0]) for r in rows[1:]] == list(range(run["n_samples"]))
    # a client that disconnects mid-download disturbs nothing
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        with client.stream("GET", f"/api/runs/{run_id}/export?format=csv") as resp:
            next(resp.iter_raw(64))
        assert client.get("/api/health").json()["status"] == "ok"
        assert client.get(f"/api/runs/{run_id}/export").text == text


def test_concurrent_clients_leave_consistent_state(server: Server) -> None:
    ids: list[str] = []
    lock = threading.Lock()
    bad: list[str] = []

    def client_thread(seed: int) -> None:
        rng = random.Random(seed)
        with httpx.Client(base_url=server.url, timeout=60.0) as client:
            for _ in range(10):
                with lock:
                    known = list(ids)
                action = rng.choice(["start", "start", "patch", "stop", "get"])
                if action == "start" or not known:
                    body = {
                        "preset": "case1",
                        "overrides": FAST | {"duration_s": rng.choice([0.5, 5.0, 60.0])},
                    }
                    r = client.post("/api/runs", json=body)
                    if r.status_code == 201:
                        with lock:
                            ids.append(r.json()["id"])
                    expected = {201, 429}
                elif action == "patch":
                    url = f"/api/runs/{rng.choice(known)}/params"
                    r = client.patch(url, json={"gain": rng.uniform(0.01, 0.1)})
                    expected = {200, 409}
                elif action == "stop":
                    r = client.post(f"/api/runs/{rng.choice(known)}/stop")
                    expected = {202, 409}
                else:
                    r = client.get(f"/api/runs/{rng.choice(known)}")
                    expected = {200}
                if r.status_code not in expected:
                    bad.append(f"{action}: {r.status_code} {r.text}")

    threads = [threading.Thread(target=client_thread, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not bad, bad
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        for run_id in ids:
            client.post(f"/api/runs/{run_id}/stop")
        runs = [wait_ended(client, run_id) for run_id in ids]
        # the manager lets go of a run just after the store holds its end
        counts = lambda: (h := client.get("/api/health").json())["queued"] + h["running"]  # noqa: E731
        wait_for(lambda: counts() == 0, 120.0, "no run queued or running")
        for run in runs:
            assert run["status"] in {"finished", "stopped"}, run
            page = client.get(f"/api/runs/{run['id']}/samples", params={"limit": 10000}).json()
            assert page["total"] == run["n_samples"] == len(page["rows"])
            kinds = [e["kind"] for e in run["events"]]
            assert "stop" not in kinds[:-1]  # one stop at most, and nothing after it
            if run["status"] == "finished":
                assert run["n_samples"] == round(run["config"]["duration_s"] / 0.034)


def test_a_killed_server_restarts_with_runs_interrupted_and_data_intact(tmp_path: Path) -> None:
    data = tmp_path / "data"
    first = Server(data)
    try:
        with httpx.Client(base_url=first.url, timeout=60.0) as client:
            body = {"preset": "case3", "overrides": {"pace": "realtime", "duration_s": 600.0}}
            run_id = client.post("/api/runs", json=body).json()["id"]
            client.patch(f"/api/runs/{run_id}/params", json={"gain": 0.08})
            queued = client.post("/api/runs", json=body).json()["id"]

            # the gain change is applied at the cycle the run has reached when it comes (on a
            # busy machine, after the 20th): wait for its event too
            def stored() -> dict[str, Any] | None:
                run: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()
                return run if run["n_samples"] >= 20 and run["events"] else None

            seen = wait_for(stored, 120.0, "20 stored samples and the gain change")["n_samples"]
    finally:
        first.proc.send_signal(signal.SIGKILL)
        first.proc.wait(timeout=10.0)
    with sqlite3.connect(data / "runs.sqlite3") as conn:
        assert conn.execute("PRAGMA integrity_check").fetchone()[0] == "ok"
    second = Server(data)
    try:
        with httpx.Client(base_url=second.url, timeout=60.0) as client:
            run = client.get(f"/api/runs/{run_id}").json()
            assert run["status"] == "interrupted" and "server stopped" in run["reason"]
            assert run["n_samples"] >= seen
            assert [e["kind"] for e in run["events"]] == ["set"]
            assert client.get(f"/api/runs/{queued}").json()["status"] == "interrupted"
            text = client.get(f"/api/runs/{run_id}/export").text
            rows = list(csv.reader(io.StringIO(text)))
            assert [int(r[0]) for r in rows[1:]] == list(range(run["n_samples"]))
            r = client.post(f"/api/runs/{run_id}/stop")
            assert r.status_code == 409
            body = {"preset": "case1", "overrides": FAST | {"duration_s": 0.5}}
            again = client.post("/api/runs", json=body).json()["id"]
            assert wait_ended(client, again)["status"] == "finished"
    finally:
        assert second.terminate() == 0


RETIRE_HOOK = """
import threading
from server.manager import RunManager
retire, wait, delete = RunManager._retire, RunManager.wait, RunManager.delete
deleting = threading.Event()

def held(self, entry, status):  # the run's end is stored: it retires once a delete came
    deleting.wait(120)
    return retire(self, entry, status)

def waited(self, run_id, timeout_s=None):
    deleting.set()
    return wait(self, run_id, timeout_s)

def deleted(self, run_id):
    try:
        return delete(self, run_id)
    finally:
        deleting.set()

RunManager._retire, RunManager.wait, RunManager.delete = held, waited, deleted
from server.cli import console
console()
"""


def test_a_run_is_deleted_as_soon_as_its_end_can_be_read(tmp_path: Path) -> None:
    """The store holds a run's end a moment before the manager lets go of it (a hook holds
    that moment open): a DELETE then waits for it, instead of a 409 'still active' for a
    run the client has just read as finished."""
    srv = Server(tmp_path / "data", tmp_path / "hooked.log", code=RETIRE_HOOK)
    try:
        with httpx.Client(base_url=srv.url, timeout=60.0) as client:
            body = {"preset": "case1", "overrides": FAST | {"duration_s": 0.5}}
            run_id = client.post("/api/runs", json=body).json()["id"]
            assert wait_ended(client, run_id)["status"] == "finished"
            assert client.get("/api/health").json()["running"] == 1  # not let go of yet
            deleted = client.delete(f"/api/runs/{run_id}")
            assert deleted.status_code == 204, deleted.text
            assert client.get(f"/api/runs/{run_id}").status_code == 404
            assert client.get("/api/health").json()["running"] == 0
        assert srv.terminate() == 0
    finally:
        srv.kill()


def test_the_httpx_example_runs_the_three_cases(server: Server, tmp_path: Path) -> None:
    out = tmp_path / "csv"
    argv = [sys.executable, str(ROOT / "examples" / "api_three_cases.py"), "--url", server.url]
    argv += ["--out", str(out), "--set", 'feature_source="projection"', "--set", "duration_s=3"]
    done = subprocess.run(argv, capture_output=True, text=True, timeout=600, check=False)
    assert done.returncode == 0, done.stderr
    lines = done.stdout.strip().splitlines()
    assert [line.split('"case": "')[1][:5] for line in lines] == ["case1", "case2", "case3"]
    for case in ("case1", "case2", "case3"):
        header = (out / f"{case}.csv").read_text().splitlines()[0].split(",")
        assert header == sample_columns(preset(case))
    refused = subprocess.run(  # a bad override: the field the server names, no traceback
        [*argv, "--set", "gain=5"], capture_output=True, text=True, timeout=600, check=False
    )
    assert refused.returncode == 2, refused.stderr
    assert "refused: body.overrides.gain:" in refused.stderr
    assert "Traceback" not in refused.stderr
