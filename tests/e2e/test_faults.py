"""Faults against a real ``pa10-servo serve`` (uvicorn) on a free loopback port.

- clients that drop the connection in the middle of a large CSV download (raw
  sockets): the server keeps serving, leaks no descriptor, the run is intact;
- runs whose numbers blow up (a runaway command, an overflowing Ĵ) end
  ``failed`` with the reason and their data while the server keeps answering;
  a singular Ĵ (a blind joint, parallel rows) is damped or rank-cut: small
  finite commands, the run ends normally;
- a server killed (kill -9) in the middle of a run's delete (a hook blocks it between
  two chunks): the run is never shown half deleted, the restarted server finishes the
  delete, and every other run, event, preset and study is intact;
- a server killed (kill -9) after drawing a figure: every process it started ends too
  (its figure processes waited for work forever, ~160 MB each);
- a really full data disk (a 4 MB tmpfs mounted on the data directory, which
  needs root as in CI, filled by a file while a run writes): the run ends
  ``failed`` with a clear reason, a new run gets 507 (or fails the same way),
  nothing is corrupted, and the server goes on once the file is deleted.
  Without the mount (not root, no ``mount``, or
  ``PA10_SERVO_TEST_SIMULATE_FULL_DISK=1``) the test falls back to SQLite's
  ``max_page_count`` in process and says so with a warning. The mount is
  always removed.

Other faults (a lost target, a crash inside a cycle, kill -9 and restart, the
store's own full-disk rollback) are in test_run, test_manager, test_store and
test_uvicorn_e2e.
"""

from __future__ import annotations

import contextlib
import csv
import io
import os
import socket
import sqlite3
import struct
import time
import warnings
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest

from server.export import to_csv_bytes
from server.settings import DB_FILE
from server.sim.columns import sample_columns
from server.sim.config import preset
from server.store import RunStore
from tests.support.disk import fill, integrity, mount_tmpfs, unmount
from tests.support.live_server import ENDED, Server, wait_ended, wait_for

FAST = {"feature_source": "projection", "pace": "fast"}
STEP = {"schedule": {"kind": "steps", "steps": [{"t_s": 0.5, "offset_px": [-30.0]}]}}
STEP2 = {"schedule": {"kind": "steps", "steps": [{"t_s": 0.5, "offset_px": [-20.0, 10.0]}]}}
SEEDED_ROWS = 20_000  #: a ~12 MB CSV: far more than the loopback socket buffers hold
SIMULATE_ENV = "PA10_SERVO_TEST_SIMULATE_FULL_DISK"

# the tests share one server (a module fixture): one xdist worker runs them all
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("faults")]


def open_fds(pid: int) -> int:
    """Open file descriptors of a process."""
    return len(os.listdir(f"/proc/{pid}/fd"))


def csv_k(text: str) -> list[int]:
    """The cycle index column of a CSV export."""
    return [int(row[0]) for row in list(csv.reader(io.StringIO(text)))[1:]]


def seed_run(store: RunStore, n_rows: int, seed: int) -> tuple[str, bytes]:
    """Store a finished CASE 3 run of ``n_rows`` random rows; its id and its CSV export."""
    config = preset("case3", FAST | {"duration_s": 1000.0})
    columns = sample_columns(config)
    rows = np.random.default_rng(seed).standard_normal((n_rows, len(columns)))
    rows[:, 0] = np.arange(n_rows)
    rows[:, 1] = np.arange(n_rows) * config.control_period_s
    run_id = store.create_run(config.model_dump(mode="json"), "case3", status="running")
    store.set_columns(run_id, columns)
    for k in range(0, n_rows, 5000):
        store.append_samples(run_id, k, rows[k : k + 5000])
    store.finish_run(run_id, "finished", "seeded by the test")
    return run_id, to_csv_bytes(columns, rows)


def raw(db: Path, sql: str) -> list[tuple[Any, ...]]:
    """Rows of ``sql`` read straight from the database file (no RunStore)."""
    with contextlib.closing(sqlite3.connect(db)) as conn:
        return conn.execute(sql).fetchall()


# --- a shared server with one large run, written straight into its store -------------
@pytest.fixture(scope="module")
def seeded(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Server, str, bytes]]:
    """A server whose store holds one finished run of SEEDED_ROWS random rows."""
    root = tmp_path_factory.mktemp("faults")
    data = root / "data"
    with RunStore(data / DB_FILE) as store:
        run_id, csv_bytes = seed_run(store, SEEDED_ROWS, 8)
    server = Server(data, root / "server.log")
    try:
        yield server, run_id, csv_bytes
    finally:
        if server.proc.poll() is None:
            assert server.terminate() == 0
        server.kill()


def _abort(sock: socket.socket) -> None:
    """Close with an RST (SO_LINGER 0), as a crashed client or a dropped link would."""
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_LINGER, struct.pack("ii", 1, 0))
    sock.close()


def _open_download(server: Server, request: bytes) -> tuple[socket.socket, bytes]:
    """A CSV download that the server has started to answer with 200; its first bytes.

    While ``MAX_CSV_STREAMS`` earlier downloads are still streaming (the server has not yet
    noticed that their clients went) it answers 429: then this waits for a slot, as a
    client would. Only a slot never given back (a leak) reaches the timeout.
    """
    deadline = time.monotonic() + 120.0
    while True:
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=30.0)
        sock.sendall(request)
        got = sock.recv(65536)
        if got.startswith(b"HTTP/1.1 200"):
            return sock, got
        sock.close()
        assert got.startswith(b"HTTP/1.1 429"), got[:200]
        assert time.monotonic() < deadline, "the dropped downloads never gave their slot back"
        time.sleep(0.05)


def _drop_downloads(server: Server, run_id: str, rounds: int) -> None:
    request = (
        f"GET /api/runs/{run_id}/export?format=csv HTTP/1.1\r\n"
        f"Host: 127.0.0.1:{server.port}\r\nAccept: */*\r\n\r\n"
    ).encode()
    for i in range(rounds):
        sock, got = _open_download(server, request)
        while len(got) < 64 * 1024:  # the headers and the first rows
            chunk = sock.recv(65536)
            assert chunk, "the server closed the download early"
            got += chunk
        if i % 2:
            _abort(sock)
        else:
            sock.close()  # unread data in the buffer: the kernel resets the connection too
    # several at once, dropped before reading anything (beyond the streams allowed at once
    # the server answers 429 at once: an answer too)
    socks = [socket.create_connection(("127.0.0.1", server.port), timeout=30.0) for _ in range(6)]
    for sock in socks:
        sock.sendall(request)
    for sock in socks:
        assert sock.recv(1)  # the server has started to answer
        _abort(sock)


def test_clients_dropping_a_large_csv_download_leave_the_server_serving(
    seeded: tuple[Server, str, bytes],
) -> None:
    server, run_id, expected = seeded
    assert len(expected) > 8 * 2**20  # the server is still streaming when the client goes
    _drop_downloads(server, run_id, 2)  # warm-up: request threads and their connections
    with httpx.Client(base_url=server.url, timeout=30.0) as client:
        assert client.get("/api/health").status_code == 200
    fds_before = open_fds(server.pid)
    _drop_downloads(server, run_id, 16)
    assert server.proc.poll() is None
    with httpx.Client(base_url=server.url, timeout=60.0) as client:
        assert client.get("/api/health").json()["status"] == "ok"
        run = client.get(f"/api/runs/{run_id}").json()
        assert (run["status"], run["n_samples"]) == ("finished", SEEDED_ROWS)
        # every slot comes back once the server has noticed the dropped clients
        export = wait_for(
            lambda: (r := client.get(f"/api/runs/{run_id}/export")).status_code != 429 and r,
            120.0,
            "a CSV stream slot",
        )
        assert export.status_code == 200 and export.content == expected
    # a connection (or a cursor) kept per dropped download would show here; the request
    # threads' own connections close with their threads
    wait_for(lambda: open_fds(server.pid) <= fds_before + 4, 120.0, "the descriptors to be freed")
    assert integrity(server.data / DB_FILE) == "ok"


# --- runs whose numbers blow up ---------------------------------------------------------
@pytest.mark.parametrize(
    ("overrides", "words"),
    [
        # Ĵ(0) 100× too small: the first command after the target step is 300 deg
        ({"J0": [[0.1, 0.0]], "gain": 1.0, "target": STEP}, ["t=0.510 s", "u_deg", "max_step"]),
        # Ĵ(0) = 1e308: Ĵ·Φ^(-1/2) overflows at the first update (never a silent u = 0)
        ({"J0": [[1e308, 1e308]], "target": STEP}, ["t=0.034 s", "overflow", "inf"]),
    ],
    ids=["runaway-command", "overflowing-estimate"],
)
def test_a_run_whose_numbers_blow_up_ends_failed_while_the_server_answers(
    seeded: tuple[Server, str, bytes], overrides: dict[str, Any], words: list[str]
) -> None:
    server, _, _ = seeded
    with httpx.Client(base_url=server.url, timeout=30.0) as client:
        body = {"preset": "case3", "overrides": FAST | {"duration_s": 30.0} | overrides}
        created = client.post("/api/runs", json=body)
        assert created.status_code == 201, created.text
        run = wait_ended(client, created.json()["id"])
        reason = run["reason"]
        assert run["status"] == "failed" and reason.startswith("numerical failure at t="), reason
        assert all(w in reason for w in words), reason
        t_fail = float(reason.removeprefix("numerical failure at t=").split(" s")[0])
        n = round(t_fail / 0.034)
        assert run["n_samples"] == n  # every cycle before the failure is kept
        assert csv_k(client.get(f"/api/runs/{run['id']}/export").text) == list(range(n))
        assert client.get("/api/health").json()["status"] == "ok"
        normal = client.post("/api/runs", json={"preset": "case3", "overrides": FAST})
        assert wait_ended(client, normal.json()["id"])["status"] == "finished"


@pytest.mark.parametrize(
    "J0",
    [
        # rank 1: neither feature sees joint 2 (an all-zero row is refused: test_config)
        [[0.0, -10.0], [0.0, -1.0]],
        # rank 1, parallel rows: the pseudo-inverse's rank cut drops the null direction
        # instead of damping it into a spurious gain that made the estimate run away
        [[1.0, 2.0], [2.0, 4.0]],
    ],
    ids=["blind-joint", "parallel-rows"],
)
def test_a_singular_jacobian_estimate_is_damped_and_the_run_ends_normally(
    seeded: tuple[Server, str, bytes], J0: list[list[float]]
) -> None:
    server, _, _ = seeded
    with httpx.Client(base_url=server.url, timeout=30.0) as client:
        singular = {"features": ["u", "v"], "J0": J0, "target": STEP2}
        body = {"preset": "case3", "overrides": FAST | {"duration_s": 6.0} | singular}
        run = wait_ended(client, client.post("/api/runs", json=body).json()["id"])
        assert (run["status"], run["reason"]) == ("finished", None)
        page = client.get(f"/api/runs/{run['id']}/samples", params={"limit": 10000}).json()
        assert page["total"] == run["n_samples"] == round(6.0 / 0.034)
        u = [page["columns"].index(c) for c in page["columns"] if c.startswith("u_")]
        commands = np.array([[row[i] for i in u] for row in page["rows"]], dtype=float)
        assert np.isfinite(commands).all()  # null (NaN) would fail here
        assert np.abs(commands).max() < 1.0  # damped: small steps, no runaway
        assert client.get("/api/health").json()["status"] == "ok"


# --- kill -9 in the middle of a delete ---------------------------------------------------
DELETED_ROWS = 20_000  #: ~13 chunks of a delete (each ~1,560 rows of the CASE 3 columns)
PAUSED_AFTER = 3  #: chunks the hooked server commits before it blocks, waiting for its kill
DELETE_HOOK = """
import pathlib, threading
from server.store import RunStore
marker, chunk = pathlib.Path(MARKER), RunStore._delete_chunk

def paused(self, run_id, rows):
    more = chunk(self, run_id, rows)
    with marker.open("a") as out:
        out.write(run_id + "\\n")
    if len(marker.read_text().split()) >= PAUSED_AFTER:
        threading.Event().wait()  # the server is killed here, between two chunks
    return more

RunStore._delete_chunk = paused
from server.cli import console
console()
"""


def test_a_server_killed_in_the_middle_of_a_delete_finishes_it_at_restart(
    tmp_path: Path,
) -> None:
    data, marker = tmp_path / "data", tmp_path / "chunks"
    db = data / DB_FILE
    with RunStore(db) as store:
        gone, _ = seed_run(store, DELETED_ROWS, 1)
        kept, kept_csv = seed_run(store, 3000, 2)
        store.append_event(kept, 0.5, "target_changed", {"offset_px": [1.0]})
        store.save_preset("kept", "not deleted", preset("case1").model_dump(mode="json"))
        study = "5" * 32
        store.create_study(study, "kept", {"name": "kept"}, backend="local", points=[{}])
        store.create_run({}, status="finished", study_id=study, study_point={"index": 0})
    code = DELETE_HOOK.replace("MARKER", repr(str(marker)))
    code = code.replace("PAUSED_AFTER", str(PAUSED_AFTER))
    server = Server(data, tmp_path / "hooked.log", code=code)
    try:
        # the DELETE is sent and never answered: its request thread blocks in the hook
        sock = socket.create_connection(("127.0.0.1", server.port), timeout=30.0)
        sock.sendall(
            f"DELETE /api/runs/{gone} HTTP/1.1\r\nHost: 127.0.0.1:{server.port}\r\n\r\n".encode()
        )
        chunks = lambda: marker.exists() and len(marker.read_text().split()) >= PAUSED_AFTER  # noqa: E731
        wait_for(chunks, 120.0, f"{PAUSED_AFTER} chunks of the delete")
        left = raw(db, f"SELECT COUNT(*) FROM samples WHERE run_id = '{gone}'")[0][0]
        assert 0 < left < DELETED_ROWS  # half deleted on disk ...
        with httpx.Client(base_url=server.url, timeout=30.0) as client:  # ... and never shown
            assert client.get(f"/api/runs/{gone}").status_code == 404
            assert client.get(f"/api/runs/{gone}/export").status_code == 404
            assert client.get(f"/api/runs/{gone}/samples").status_code == 404
            listed = [r["id"] for r in client.get("/api/runs").json()["runs"]]
            assert gone not in listed and kept in listed
        server.kill()  # kill -9 mid-delete
        sock.close()
    finally:
        server.kill()
    assert raw(db, f"SELECT COUNT(*) FROM samples WHERE run_id = '{gone}'") == [(left,)]
    assert raw(db, f"SELECT deleting_at IS NOT NULL FROM runs WHERE id = '{gone}'") == [(1,)]

    again = Server(data, tmp_path / "restarted.log")  # opening the store finishes the delete
    try:
        with httpx.Client(base_url=again.url, timeout=60.0) as client:
            assert client.get(f"/api/runs/{gone}").status_code == 404
            run = client.get(f"/api/runs/{kept}").json()
            assert (run["status"], run["n_samples"]) == ("finished", 3000)
            assert [e["kind"] for e in run["events"]] == ["target_changed"]
            assert client.get(f"/api/runs/{kept}/export").content == kept_csv
            assert client.get("/api/presets/kept").json()["description"] == "not deleted"
        assert again.terminate() == 0
    finally:
        again.kill()
    for table in ("runs", "samples", "events"):
        key = "id" if table == "runs" else "run_id"
        assert raw(db, f"SELECT COUNT(*) FROM {table} WHERE {key} = '{gone}'") == [(0,)]
    assert raw(db, "SELECT COUNT(*) FROM runs") == [(2,)]  # the kept run and the study's
    assert raw(db, f"SELECT COUNT(*) FROM studies WHERE id = '{study}'") == [(1,)]
    assert integrity(db) == "ok"


# --- kill -9 after a figure -----------------------------------------------------------------
def descendants(pid: int) -> set[int]:
    """Every process below ``pid`` (from /proc)."""
    parents: dict[int, int] = {}
    for entry in os.listdir("/proc"):
        with contextlib.suppress(OSError, ValueError, IndexError):
            parents[int(entry)] = int(
                Path(f"/proc/{entry}/stat").read_text().rsplit(")")[-1].split()[1]
            )
    found, frontier = set(), [pid]
    while frontier:
        parent = frontier.pop()
        for child, ppid in parents.items():
            if ppid == parent and child not in found:
                found.add(child)
                frontier.append(child)
    return found


def running(pid: int) -> bool:
    """Whether process ``pid`` still runs (an exited one that nobody reaped does not)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_a_killed_servers_processes_end_with_it(tmp_path: Path) -> None:
    data = tmp_path / "data"
    with RunStore(data / DB_FILE) as store:
        run_id, _ = seed_run(store, 500, 3)
    server = Server(data, tmp_path / "figures.log")
    try:
        with httpx.Client(base_url=server.url, timeout=60.0) as client:
            figure = client.get(f"/api/runs/{run_id}/figures/error.png")
            assert figure.status_code == 200, figure.text  # drawn in a process of its own
        started = descendants(server.pid)
        assert started  # the run workers and the figure process
    finally:
        server.kill()
    left = lambda: {pid for pid in started if running(pid)}  # noqa: E731
    wait_for(lambda: not left(), 120.0, "the processes of the killed server to end")


# --- a full data disk ---------------------------------------------------------------------
def wait_stored_end(client: httpx.Client, run_id: str, timeout_s: float = 180.0) -> dict[str, Any]:
    """The run's record once it has ended; fails at once if the server let go of it unended."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()
        if run["status"] in ENDED:
            return run
        health = client.get("/api/health").json()
        if health["running"] == 0 and health["queued"] == 0:  # the manager let go of it
            run = client.get(f"/api/runs/{run_id}").json()  # stored before it lets go
            assert run["status"] in ENDED, (
                f"run {run_id} has ended in the server but is still {run['status']!r} in the"
                " store: its end (status, reason) was never stored on the full disk"
            )
            return run
        time.sleep(0.05)
    raise AssertionError(f"run {run_id} did not end")


def _start_long_run(client: httpx.Client, min_samples: int) -> str:
    body = {"preset": "case3", "overrides": FAST | {"duration_s": 600.0}}
    created = client.post("/api/runs", json=body)
    assert created.status_code == 201, created.text
    run_id = str(created.json()["id"])
    wait_for(
        lambda: client.get(f"/api/runs/{run_id}").json()["n_samples"] >= min_samples,
        120.0,
        "the first samples to be stored",
    )
    return run_id


def _check_failed_clearly(client: httpx.Client, run_id: str, min_samples: int) -> None:
    run = wait_stored_end(client, run_id)
    assert run["status"] == "failed", run
    assert run["reason"].startswith("storing the run failed: StoreFullError: run store")
    assert "is full" in run["reason"] and "free disk space" in run["reason"]
    assert min_samples <= run["n_samples"] < round(600.0 / 0.034)
    assert client.get("/api/health").json()["status"] == "ok"
    # what was stored before the disk filled is whole and in order
    assert csv_k(client.get(f"/api/runs/{run_id}/export").text) == list(range(run["n_samples"]))


def test_a_full_data_disk_fails_the_run_clearly_and_corrupts_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    disk = tmp_path / "disk"
    if os.environ.get(SIMULATE_ENV) or not mount_tmpfs(disk, "4m"):
        warnings.warn(
            "no tmpfs mount here (needs root): full disk simulated with SQLite max_page_count",
            stacklevel=1,
        )
        _simulated_full_disk(tmp_path, monkeypatch)
        return
    server: Server | None = None
    try:
        server = Server(disk / "data", tmp_path / "server.log")
        with httpx.Client(base_url=server.url, timeout=30.0) as client:
            run_id = _start_long_run(client, 100)
            filler = fill(disk)  # the disk fills up while the run is writing
            _check_failed_clearly(client, run_id, 100)
            # a new run is refused with 507, or accepted and then fails the same clear way
            again = client.post("/api/runs", json={"preset": "case1", "overrides": FAST})
            if again.status_code == 507:
                assert "is full" in again.json()["detail"]
            else:
                assert again.status_code == 201, again.text
                other = wait_stored_end(client, again.json()["id"])
                assert other["status"] == "failed" and "is full" in other["reason"], other
            assert client.get("/api/runs").status_code == 200  # reading goes on
            # space again: the same server goes on without a restart
            filler.unlink()
            body = {"preset": "case1", "overrides": FAST | {"duration_s": 1.0}}
            created = client.post("/api/runs", json=body)
            assert created.status_code == 201, created.text
            assert wait_stored_end(client, created.json()["id"])["status"] == "finished"
            assert client.delete(f"/api/runs/{run_id}").status_code == 204
        assert server.terminate() == 0
        assert integrity(server.data / DB_FILE) == "ok"
    finally:
        if server is not None:
            server.kill()
        unmount(disk)


def _simulated_full_disk(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The fallback: every store connection gets a page limit ~400 kB above the schema."""
    from fastapi.testclient import TestClient

    from server import store as store_module
    from server.app import create_app
    from server.settings import Settings

    settings = Settings(data_dir=tmp_path / "data", web_dir=None, flush_every_s=0.1)
    RunStore(settings.db_path).close()  # the schema
    with contextlib.closing(sqlite3.connect(settings.db_path)) as conn:
        limit = int(conn.execute("PRAGMA page_count").fetchone()[0]) + 100
    connect = sqlite3.connect

    def limited(*args: Any, **kwargs: Any) -> sqlite3.Connection:
        conn = connect(*args, **kwargs)
        conn.execute(f"PRAGMA max_page_count = {limit}")
        return conn

    monkeypatch.setattr(store_module.sqlite3, "connect", limited)
    with TestClient(create_app(settings)) as client:
        _check_failed_clearly(client, _start_long_run(client, 1), 1)
    monkeypatch.undo()
    assert integrity(settings.db_path) == "ok"
