"""A full data disk (a real 4 MB tmpfs): deleting runs and restarting still work, a 507 says
how much space the server needs, and the server takes runs again once there is room.

Needs root to mount the tmpfs (CI runs as root); elsewhere it is skipped.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from server.settings import DB_FILE
from tests.support.disk import fill, integrity, mount_tmpfs, unmount
from tests.support.live_server import Server, wait_ended, wait_for

FAST = {"feature_source": "projection", "pace": "fast"}


@pytest.fixture
def disk(tmp_path: Path) -> Iterator[Path]:
    mount = tmp_path / "disk"
    if not mount_tmpfs(mount, "4m"):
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


def test_delete_and_restart_work_on_a_full_disk(disk: Path, tmp_path: Path) -> None:
    data, log = disk / "data", tmp_path / "server.log"
    first = Server(data, log)
    try:
        with httpx.Client(base_url=first.url, timeout=30) as c:
            done = start(c, 1.0)
            assert wait_ended(c, done)["status"] == "finished"
            live = start(c, 600.0)
            wait_for(lambda: c.get(f"/api/runs/{live}").json()["n_samples"] >= 50, 30, "samples")
        first.kill()  # a crash: the long run is left 'running' in the store
    finally:
        first.kill()
    assert (data / f"{DB_FILE}.reserve").exists()
    filler = fill(disk)  # and the disk fills up while the server is down

    second = Server(data, log)  # start-up writes (mark_interrupted) on the full disk
    try:
        with httpx.Client(base_url=second.url, timeout=30) as c:
            crashed = c.get(f"/api/runs/{live}").json()
            assert crashed["status"] == "interrupted", crashed
            assert crashed["n_samples"] >= 50

            refused = c.post("/api/runs", json={"preset": "case1", "overrides": FAST})
            assert refused.status_code == 507, refused.text
            body: dict[str, Any] = refused.json()
            assert body["needed_bytes"] > body["free_bytes"]
            assert "needs" in body["detail"] and "delete runs" in body["detail"]

            assert c.delete(f"/api/runs/{live}").status_code == 204
            assert c.delete(f"/api/runs/{done}").status_code == 204
            assert c.get(f"/api/runs/{live}").status_code == 404
            assert c.get("/api/runs").json()["runs"] == []

            filler.unlink()  # room again: the same server takes runs without a restart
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
    server = Server(disk / "data", tmp_path / "server.log")
    try:
        with httpx.Client(base_url=server.url, timeout=30) as c:
            run_id = start(c, 600.0)
            wait_for(lambda: c.get(f"/api/runs/{run_id}").json()["n_samples"] >= 50, 30, "rows")
            fill(disk)
            run = wait_ended(c, run_id, 120)
            assert run["status"] == "failed" and "is full" in run["reason"], run
            time.sleep(0.2)
            refused = c.post("/api/runs", json={"preset": "case1", "overrides": FAST})
            assert refused.status_code == 507, refused.text
            assert c.delete(f"/api/runs/{run_id}").status_code == 204
        assert server.terminate() == 0
    finally:
        server.kill()
