"""A full data disk (a real 8 MB tmpfs, a 0.8 MB reserve): deleting runs and restarting
still work, a 507 says how much space the server needs, and the server takes runs again
once there is room.

Needs root to mount the tmpfs (CI runs as root); elsewhere it is skipped.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.settings import DB_FILE
from server.store import RunStore
from tests.support.disk import fill, integrity, mount_tmpfs, unmount
from tests.support.live_server import Server, wait_ended, wait_for

FAST = {"feature_source": "projection", "pace": "fast"}
BIG_ROWS = 4000
ENV = {"PA10_SERVO_STORE_RESERVE_MB": "0.8"}


@pytest.fixture
def disk(tmp_path: Path) -> Iterator[Path]:
    mount = tmp_path / "disk"
    if not mount_tmpfs(mount, "8m"):
        pytest.skip("needs root to mount a tmpfs (CI runs as root)")
    try:
        yield mount
    finally:
        unmount(mount)


def start(client: httpx.Client, duration_s: float) -> str:
    body = {"preset": "case3", "overrides": FAST | {"duration_s": duration_s}}
    r = client.post("/api/runs", json=body)
    assert r.status_code == 201, r.text
    return str(r.json()["id"])


def start_on_a_full_disk(client: httpx.Client) -> str | None:
    """A long run asked for on a full disk: its id once it has failed the clear way (SQLite
    found room in its own files, the WAL a crash left, to store the run and some rows), or
    None when it was refused with a 507 (no room even for its record: how much room the
    crashed WAL has beyond its last commit depends on where in it the crash came)."""
    body = {"preset": "case3", "overrides": FAST | {"duration_s": 600.0}}
    created = client.post("/api/runs", json=body)
    if created.status_code == 507:
        assert "needs" in created.json()["detail"], created.text
        return None
    assert created.status_code == 201, created.text
    ended = wait_ended(client, created.json()["id"], 120)
    assert ended["status"] == "failed" and "is full" in ended["reason"], ended
    return str(ended["id"])


def assert_a_new_run_is_refused(client: httpx.Client) -> None:
    """On a full disk a new run is refused with a 507 saying what is needed; or, where
    SQLite still found room in its own files (its WAL), accepted and failed at once the
    same clear way (and deleted)."""
    refused = client.post("/api/runs", json={"preset": "case1", "overrides": FAST})
    if refused.status_code == 201:
        other = wait_ended(client, refused.json()["id"], 120)
        assert other["status"] == "failed" and "is full" in other["reason"], other
        assert client.delete(f"/api/runs/{other['id']}").status_code == 204
        return
    assert refused.status_code == 507, refused.text
    body: dict[str, Any] = refused.json()
    assert body["needed_bytes"] > body["free_bytes"]
    assert "needs" in body["detail"] and "delete runs" in body["detail"]


def test_delete_and_restart_work_on_a_full_disk(disk: Path, tmp_path: Path) -> None:
    data, log = disk / "data", tmp_path / "server.log"
    first = Server(data, log, env=ENV)
    try:
        with httpx.Client(base_url=first.url, timeout=30) as c:
            done = start(c, 1.0)
            assert wait_ended(c, done)["status"] == "finished"
            live = start(c, 600.0)
            # ~1.3 MB of samples: more than the 0.8 MB reserve, so its delete must go
            # in chunks (one transaction would need the run's size in the WAL)
            big = lambda: c.get(f"/api/runs/{live}").json()["n_samples"] >= BIG_ROWS  # noqa: E731
            wait_for(big, 120, "rows")
        first.kill()  # a crash: the long run is left 'running' in the store
    finally:
        first.kill()
    assert (data / f"{DB_FILE}.reserve.0").exists()
    filler = fill(disk)  # and the disk fills up while the server is down

    second = Server(data, log, env=ENV)  # start-up writes (mark_interrupted) on the full disk
    try:
        with httpx.Client(base_url=second.url, timeout=30) as c:
            crashed = c.get(f"/api/runs/{live}").json()
            assert crashed["status"] == "interrupted", crashed
            assert crashed["n_samples"] >= BIG_ROWS

            # SQLite may still find room in its own files (the old WAL): a run started
            # now writes until it stops at the full disk, its end stored (else: a 507)
            fill(disk, "filler2")
            stuck = start_on_a_full_disk(c)
            fill(disk, "filler3")  # whatever the failed run's end gave back

            assert_a_new_run_is_refused(c)

            for run_id in (live, done, *([stuck] if stuck else [])):  # the big one first
                gone = c.delete(f"/api/runs/{run_id}")
                assert gone.status_code == 204, gone.text
            assert c.get(f"/api/runs/{live}").status_code == 404
            assert c.get("/api/runs").json()["runs"] == []

            filler.unlink()  # room again: the same server takes runs without a restart
            (disk / "filler2").unlink()
            (disk / "filler3").unlink()
            again = start(c, 1.0)
            assert wait_ended(c, again)["status"] == "finished"
            assert c.get("/api/health").status_code == 200
        assert second.terminate() == 0
    finally:
        second.kill()
    assert integrity(data / DB_FILE) == "ok"


def test_a_run_that_fills_the_disk_ends_stored_and_its_delete_works(
    disk: Path, tmp_path: Path
) -> None:
    server = Server(disk / "data", tmp_path / "server.log", env=ENV)
    try:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            run_id = start(c, 600.0)
            wait_for(lambda: c.get(f"/api/runs/{run_id}").json()["n_samples"] >= 50, 120, "rows")
            fill(disk)
            run = wait_ended(c, run_id, 120)
            assert run["status"] == "failed" and "is full" in run["reason"], run
            filler2 = fill(disk, "filler2")  # whatever the failed run's end gave back
            assert_a_new_run_is_refused(c)
            filler2.unlink()
            assert c.delete(f"/api/runs/{run_id}").status_code == 204
        assert server.terminate() == 0
    finally:
        server.kill()


def test_a_new_thread_reads_the_store_on_a_full_disk(disk: Path) -> None:
    # every request thread opens its own connection: opening must not write (setting
    # auto_vacuum on an existing file did, and failed on a full disk: reads gave 507)
    store = RunStore(disk / "data" / DB_FILE)
    try:
        assert store.list_runs() == []
        filler = fill(disk)
        try:
            got: list[object] = []
            reader = threading.Thread(target=lambda: got.append(store.list_runs()))
            reader.start()
            reader.join(60)
            assert got == [[]], got
        finally:
            filler.unlink()
    finally:
        store.close()
