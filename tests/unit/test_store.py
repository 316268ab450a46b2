"""Tests for the SQLite run store (server.store)."""

from __future__ import annotations

import os
import re
import signal
import sqlite3
import subprocess
import sys
import textwrap
import threading
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis.extra import numpy as hnp

from server.store import (
    INTERRUPTED_REASON,
    SCHEMA_VERSION,
    RunNotFound,
    RunStore,
    StoreError,
    StoreFullError,
)

REPO = Path(__file__).resolve().parents[2]
COLS = ["k", "t_s", "e_u_px", "e_v_px", "q1_deg", "tau1_Nm"]
ISO_UTC = r"^\d{4}-\d\d-\d\dT\d\d:\d\d:\d\d\.\d{6}Z$"


@pytest.fixture
def store(tmp_path: Path) -> Iterator[RunStore]:
    s = RunStore(tmp_path / "runs.db")
    yield s
    s.close()


def _rows(n: int, width: int = len(COLS), k0: int = 0, seed: int = 0) -> np.ndarray:
    rows = np.random.default_rng(seed).normal(size=(n, width)) * 1e3
    rows[:, 0] = np.arange(k0, k0 + n)
    return rows


def _new_run(store: RunStore, cols: list[str] = COLS) -> str:
    run_id = store.create_run({"gain": 0.5})
    store.set_columns(run_id, cols)
    return run_id


def _raw(path: Path, sql: str) -> list[tuple]:
    with sqlite3.connect(path) as conn:
        return conn.execute(sql).fetchall()


def test_run_round_trip(store: RunStore) -> None:
    config = {"gain": 0.5, "target": [1.0, 2.0], "nested": {"n": np.int64(3)}, "s": "é"}
    run_id = store.create_run(config, preset="circle")
    assert len(run_id) == 32 and int(run_id, 16) >= 0
    run = store.get_run(run_id)
    assert run is not None
    assert (run.status, run.preset, run.columns, run.n_samples) == ("queued", "circle", None, 0)
    assert run.config == {"gain": 0.5, "target": [1.0, 2.0], "nested": {"n": 3}, "s": "é"}
    assert run.created_at.endswith("Z") and run.started_at is None and run.ended_at is None
    store.set_columns(run_id, COLS)
    store.mark_running(run_id)
    store.finish_run(run_id, "finished", reason="converged", summary={"rms_px": 0.25})
    run = store.get_run(run_id)
    assert run is not None and run.columns == tuple(COLS)
    assert (run.status, run.reason, run.summary) == ("finished", "converged", {"rms_px": 0.25})
    for stamp in (run.created_at, run.started_at, run.ended_at):
        assert stamp is not None
        assert re.match(ISO_UTC, stamp)
    assert run.created_at <= run.started_at <= run.ended_at  # type: ignore[operator]


def test_ids_are_unique(store: RunStore) -> None:
    ids = {store.create_run({}) for _ in range(50)}
    assert len(ids) == 50


def test_samples_round_trip_exact(store: RunStore) -> None:
    run_id = _new_run(store)
    rows = _rows(250)
    rows[3, 2], rows[4, 3], rows[5, 4] = np.nan, np.inf, -0.0
    store.append_samples(run_id, 0, rows[:100])
    store.append_samples(run_id, 100, rows[100:])
    cols, got = store.samples(run_id)
    assert cols == COLS and got.dtype == np.float64 and got.shape == rows.shape
    np.testing.assert_array_equal(got, rows)
    assert np.signbit(got[5, 4])
    run = store.get_run(run_id)
    assert run is not None and run.n_samples == 250


@settings(max_examples=30, deadline=None)
@given(hnp.arrays(np.float64, hnp.array_shapes(min_dims=2, max_dims=2, max_side=20)))
def test_samples_bit_exact_for_any_floats(tmp_path_factory: pytest.TempPathFactory, rows) -> None:
    with RunStore(tmp_path_factory.mktemp("h") / "runs.db") as s:
        run_id = s.create_run({})
        s.set_columns(run_id, [f"c{i}" for i in range(rows.shape[1])])
        s.append_samples(run_id, 0, rows)
        _, got = s.samples(run_id)
    assert got.tobytes() == rows.astype("<f8").tobytes()


def test_samples_offset_and_limit(store: RunStore) -> None:
    run_id = _new_run(store)
    rows = _rows(100)
    store.append_samples(run_id, 0, rows)
    np.testing.assert_array_equal(store.samples(run_id, offset=10, limit=5)[1], rows[10:15])
    np.testing.assert_array_equal(store.samples(run_id, offset=95)[1], rows[95:])
    np.testing.assert_array_equal(store.samples(run_id, limit=0)[1], rows[:0])
    assert store.samples(run_id, offset=200)[1].shape == (0, len(COLS))
    with pytest.raises(ValueError):
        store.samples(run_id, offset=-1)
    np.testing.assert_array_equal(store.samples(run_id, stride=7)[1], rows[::7])
    with pytest.raises(ValueError, match="stride"):
        store.samples(run_id, stride=0)


def test_samples_are_ordered_by_k_not_insertion(store: RunStore) -> None:
    run_id = _new_run(store)
    rows = _rows(20)
    store.append_samples(run_id, 10, rows[10:])
    store.append_samples(run_id, 0, rows[:10])
    np.testing.assert_array_equal(store.samples(run_id)[1], rows)


def test_iter_sample_batches(store: RunStore) -> None:
    run_id = _new_run(store)
    rows = _rows(1005)
    store.append_samples(run_id, 0, rows)
    batches = list(store.iter_sample_batches(run_id, batch=200))
    assert [b.shape[0] for b in batches] == [200] * 5 + [5]
    np.testing.assert_array_equal(np.concatenate(batches), rows)
    with pytest.raises(RunNotFound):
        store.iter_sample_batches("nope")  # raised before iteration starts


def test_run_without_columns_has_no_samples(store: RunStore) -> None:
    run_id = store.create_run({})
    cols, rows = store.samples(run_id)
    assert cols == [] and rows.shape == (0, 0)
    with pytest.raises(ValueError, match="set_columns"):
        store.append_samples(run_id, 0, np.zeros((1, 3)))


def test_width_mismatch_rejected(store: RunStore) -> None:
    run_id = _new_run(store)
    store.append_samples(run_id, 0, _rows(5))
    with pytest.raises(ValueError, match="columns"):
        store.append_samples(run_id, 5, np.zeros((3, len(COLS) + 1)))
    with pytest.raises(ValueError, match="2-D"):
        store.append_samples(run_id, 5, np.zeros(len(COLS)))
    run = store.get_run(run_id)
    assert run is not None and run.n_samples == 5
    assert store.samples(run_id)[1].shape == (5, len(COLS))


def test_duplicate_k_rejected_atomically(store: RunStore) -> None:
    run_id = _new_run(store)
    store.append_samples(run_id, 0, _rows(10))
    with pytest.raises(ValueError, match="already has samples"):
        store.append_samples(run_id, 8, _rows(10, k0=8, seed=1))  # k=8,9 clash, 10.. new
    run = store.get_run(run_id)
    assert run is not None and run.n_samples == 10
    np.testing.assert_array_equal(store.samples(run_id)[1], _rows(10))


def test_columns_fixed_once_samples_exist(store: RunStore) -> None:
    run_id = _new_run(store)
    store.set_columns(run_id, ["a", "b"])  # no samples yet: may change
    store.append_samples(run_id, 0, np.zeros((1, 2)))
    store.set_columns(run_id, ["a", "b"])  # same: fine
    with pytest.raises(ValueError):
        store.set_columns(run_id, ["a", "c"])
    for bad in ([], ["a", "a"], ["a", ""]):
        with pytest.raises(ValueError):
            store.set_columns(run_id, bad)


def test_events_round_trip(store: RunStore) -> None:
    run_id = _new_run(store)
    assert store.append_event(run_id, 0.0, "started", {"q0": [0.0, 1.0]}) == 0
    assert store.append_event(run_id, 1.25, "target_changed", {"u_px": 320}) == 1
    assert store.append_event(run_id, None, "note") == 2
    evs = store.events(run_id)
    assert [(e.seq, e.t_s, e.kind, e.payload) for e in evs] == [
        (0, 0.0, "started", {"q0": [0.0, 1.0]}),
        (1, 1.25, "target_changed", {"u_px": 320}),
        (2, None, "note", {}),
    ]
    assert all(e.run_id == run_id and e.wall_time.endswith("Z") for e in evs)
    other = _new_run(store)
    assert store.append_event(other, 0.0, "started") == 0  # seq is per run
    with pytest.raises(ValueError):
        store.append_event(run_id, 0.0, "")
    found = store.run_with_events(run_id)  # the run and its events in one read
    assert found is not None and found[0] == store.get_run(run_id) and found[1] == evs
    assert store.run_with_events("0" * 32) is None


def test_unknown_run_ids(store: RunStore) -> None:
    assert store.get_run("missing") is None
    calls = [
        lambda: store.set_columns("missing", ["a"]),
        lambda: store.mark_running("missing"),
        lambda: store.finish_run("missing", "finished"),
        lambda: store.append_samples("missing", 0, np.zeros((1, 1))),
        lambda: store.append_event("missing", 0.0, "x"),
        lambda: store.events("missing"),
        lambda: store.samples("missing"),
    ]
    for call in calls:
        with pytest.raises(RunNotFound, match="missing") as info:
            call()
        assert isinstance(info.value, KeyError)
    assert store.delete_run("missing") is False


def test_invalid_status(store: RunStore) -> None:
    with pytest.raises(ValueError, match="status"):
        store.create_run({}, status="done")
    run_id = store.create_run({})
    with pytest.raises(ValueError, match="status"):
        store.finish_run(run_id, "running")
    with pytest.raises(ValueError, match="status"):
        store.list_runs(status="bogus")
    with pytest.raises(sqlite3.IntegrityError):  # the CHECK constraint backs the API up
        store._conn().execute("UPDATE runs SET status = 'bogus' WHERE id = ?", (run_id,))


def test_status_transitions(store: RunStore) -> None:
    run_id = store.create_run({})
    store.mark_running(run_id)
    store.finish_run(run_id, "stopped", reason="user")
    with pytest.raises(ValueError, match="already"):
        store.finish_run(run_id, "failed")
    with pytest.raises(ValueError):
        store.mark_running(run_id)
    run = store.get_run(run_id)
    assert run is not None and (run.status, run.reason) == ("stopped", "user")


def test_list_runs(store: RunStore) -> None:
    ids = [store.create_run({"i": i}) for i in range(5)]
    store.mark_running(ids[1])
    store.finish_run(ids[2], "failed", reason="diverged")
    assert [r.id for r in store.list_runs()] == ids[::-1]
    assert [r.id for r in store.list_runs(limit=2, offset=1)] == [ids[3], ids[2]]
    assert [r.id for r in store.list_runs(status="running")] == [ids[1]]
    assert [r.id for r in store.list_runs(status="queued")] == [ids[4], ids[3], ids[0]]


def test_delete_cascades(store: RunStore) -> None:
    keep, gone = _new_run(store), _new_run(store)
    for run_id in (keep, gone):
        store.append_samples(run_id, 0, _rows(10))
        store.append_event(run_id, 0.0, "started")
    assert store.delete_run(gone) is True
    assert store.get_run(gone) is None
    assert _raw(store.path, f"SELECT COUNT(*) FROM samples WHERE run_id = '{gone}'") == [(0,)]
    assert _raw(store.path, f"SELECT COUNT(*) FROM events WHERE run_id = '{gone}'") == [(0,)]
    assert _raw(store.path, "SELECT COUNT(*) FROM samples") == [(10,)]
    assert len(store.events(keep)) == 1


class _Crash(BaseException):
    """What a kill -9 would do in the middle of a delete (nothing after it runs)."""


def _two_runs_and_a_study(store: RunStore, rows: int = 2000) -> tuple[str, str, str]:
    """A big run to delete, one to keep (samples and events each) and a study with a run."""
    big, keep = _new_run(store), _new_run(store)
    for run_id in (big, keep):
        store.append_samples(run_id, 0, _rows(rows))
        store.append_event(run_id, 0.0, "started")
    study = "ab" * 16
    store.create_study(study, "s", {"name": "s"}, backend="local", points=[{"index": 0}])
    store.create_run({}, study_id=study, study_point={"index": 0})
    return big, keep, study


def _crash_in(
    store: RunStore, monkeypatch: pytest.MonkeyPatch, hook: Any, delete: Callable[[], object]
) -> None:
    """Run ``delete`` with ``hook`` for each of its chunks until the hook raises _Crash (a
    kill -9 at that point); then close the store."""
    monkeypatch.setattr(RunStore, "_delete_chunk", hook)
    with pytest.raises(_Crash):
        delete()
    store.close()
    monkeypatch.undo()


def _count(path: Path, table: str, run_id: str) -> int:
    """Rows of ``table`` (samples or events) of the run, read straight from the file."""
    return int(_raw(path, f"SELECT COUNT(*) FROM {table} WHERE run_id = '{run_id}'")[0][0])


def _kept_intact(store: RunStore, keep: str, study: str, rows: int = 2000) -> None:
    np.testing.assert_array_equal(store.samples(keep)[1], _rows(rows))
    assert [e.kind for e in store.events(keep)] == ["started"]
    assert store.get_study(study) is not None and len(store.study_runs(study)) == 1


def test_a_run_being_deleted_is_never_shown_and_a_reopened_store_finishes_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "runs.db"
    store = RunStore(path)
    big, keep, study = _two_runs_and_a_study(store)
    chunk = RunStore._delete_chunk
    seen: list[int] = []

    def crash_after_two(self: RunStore, run_id: str, rows: int) -> bool:
        more = chunk(self, run_id, min(rows, 300))
        seen.append(_count(path, "samples", big))
        # half deleted on disk, and no read shows any of it
        assert store.get_run(big) is None and big not in [r.id for r in store.list_runs()]
        with pytest.raises(RunNotFound):
            store.samples(big)
        with pytest.raises(RunNotFound):
            store.events(big)
        with pytest.raises(RunNotFound):  # nor does a write reach it
            store.append_samples(big, 5000, _rows(1, k0=5000))
        if len(seen) == 2:
            raise _Crash
        return more

    _crash_in(store, monkeypatch, crash_after_two, lambda: store.delete_run(big))
    assert seen == [1700, 1400]
    assert _count(path, "samples", big) == 1400  # half deleted on disk
    assert _raw(path, "SELECT COUNT(*) FROM runs") == [(3,)]
    with RunStore(path) as again:  # the next start: the delete is finished
        assert again.get_run(big) is None
        assert _count(path, "samples", big) == _count(path, "events", big) == 0
        assert [r.id for r in again.list_runs(limit=10)][1:] == [keep]
        _kept_intact(again, keep, study)
        assert again.delete_run(big) is False


def test_a_study_being_deleted_hides_its_runs_and_a_reopened_store_finishes_it(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    path = tmp_path / "runs.db"
    store = RunStore(path)
    big, keep, other = _two_runs_and_a_study(store)
    study = "cd" * 16
    store.create_study(study, "t", {"name": "t"}, backend="local", points=[{"index": 0}])
    run = store.create_run({}, study_id=study, study_point={"index": 0})
    store.set_columns(run, COLS)
    store.append_samples(run, 0, _rows(1000))

    def crash(self: RunStore, run_id: str, rows: int) -> bool:
        assert store.get_study(study) is None and store.get_run(run) is None
        assert store.study_runs(study) == [] and store.study_counts(study) == {}
        raise _Crash

    _crash_in(store, monkeypatch, crash, lambda: store.delete_study(study))
    assert _count(path, "samples", run) == 1000
    with RunStore(path) as again:
        assert _raw(path, f"SELECT COUNT(*) FROM runs WHERE study_id = '{study}'") == [(0,)]
        assert _count(path, "samples", run) == 0
        _kept_intact(again, keep, other)
        np.testing.assert_array_equal(again.samples(big)[1], _rows(2000))


def test_mark_interrupted_keeps_data(store: RunStore) -> None:
    queued, running, done = store.create_run({}), _new_run(store), store.create_run({})
    store.mark_running(running)
    store.append_samples(running, 0, _rows(30))
    store.append_event(running, 0.5, "started")
    store.finish_run(done, "finished")
    assert sorted(store.mark_interrupted()) == sorted([queued, running])
    run = store.get_run(running)
    assert run is not None and run.status == "interrupted"
    assert run.reason == INTERRUPTED_REASON and run.ended_at is not None
    assert run.n_samples == 30
    np.testing.assert_array_equal(store.samples(running)[1], _rows(30))
    assert len(store.events(running)) == 1
    done_run = store.get_run(done)
    assert done_run is not None and done_run.status == "finished"
    assert store.mark_interrupted() == []


def test_pragmas_and_schema_version(store: RunStore) -> None:
    assert _raw(store.path, "PRAGMA journal_mode") == [("wal",)]
    conn = store._conn()
    assert conn.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    assert conn.execute("PRAGMA synchronous").fetchone() == (1,)  # NORMAL
    assert conn.execute("PRAGMA foreign_keys").fetchone() == (1,)
    assert conn.execute("PRAGMA user_version").fetchone() == (SCHEMA_VERSION,)


def test_reopen_keeps_data_and_rejects_newer_schema(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "runs.db"
    with RunStore(path) as s:
        run_id = _new_run(s)
        s.append_samples(run_id, 0, _rows(3))
    with RunStore(path) as s:
        np.testing.assert_array_equal(s.samples(run_id)[1], _rows(3))
    with sqlite3.connect(path) as conn:
        conn.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    with pytest.raises(StoreError, match="newer"):
        RunStore(path)


def test_closed_store_raises(tmp_path: Path) -> None:
    s = RunStore(tmp_path / "runs.db")
    s.close()
    with pytest.raises(StoreError, match="closed"):
        s.create_run({})


def test_a_connection_opened_while_the_store_closes_is_closed_too(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """A thread past the closed check when close() runs must not keep a connection open."""
    import server.store as store_module

    s = RunStore(tmp_path / "runs.db")
    opened: list[sqlite3.Connection] = []
    real_connect = sqlite3.connect

    def connect_then_close(*args: Any, **kwargs: Any) -> sqlite3.Connection:
        conn = real_connect(*args, **kwargs)
        opened.append(conn)
        s.close()  # the store closes between the check and the registration
        return conn

    monkeypatch.setattr(store_module.sqlite3, "connect", connect_then_close)
    result: list[BaseException] = []

    def new_thread_reads() -> None:
        try:
            s.list_runs()
        except BaseException as exc:
            result.append(exc)

    t = threading.Thread(target=new_thread_reads)
    t.start()
    t.join()
    assert len(result) == 1 and isinstance(result[0], StoreError), result
    with pytest.raises(sqlite3.ProgrammingError):  # closed, not left open after close()
        opened[0].execute("SELECT 1")


def test_concurrent_writers_and_readers(store: RunStore) -> None:
    n_writers, n_batches, batch = 4, 25, 40
    run_ids = [_new_run(store) for _ in range(n_writers)]
    shared = _new_run(store)  # every writer also appends to this one, disjoint k ranges
    errors: list[BaseException] = []
    stop = threading.Event()

    def write(w: int) -> None:
        try:
            for b in range(n_batches):
                store.append_samples(run_ids[w], b * batch, _rows(batch, k0=b * batch))
                k0 = (w * n_batches + b) * batch
                store.append_samples(shared, k0, _rows(batch, k0=k0))
                store.append_event(shared, float(b), "batch", {"w": w})
        except BaseException as exc:
            errors.append(exc)

    def read() -> None:
        try:
            while not stop.is_set():
                for run_id in run_ids:
                    _, rows = store.samples(run_id)
                    assert rows.shape[0] % batch == 0  # batches are atomic
                    np.testing.assert_array_equal(rows[:, 0], np.arange(rows.shape[0]))
                    run = store.get_run(run_id)
                    assert run is not None and run.n_samples >= rows.shape[0]
                store.list_runs()
        except BaseException as exc:
            errors.append(exc)

    writers = [threading.Thread(target=write, args=(w,)) for w in range(n_writers)]
    readers = [threading.Thread(target=read) for _ in range(3)]
    for t in writers + readers:
        t.start()
    for t in writers:
        t.join(timeout=120)
    stop.set()
    for t in readers:
        t.join(timeout=60)
    assert not errors, errors
    for run_id in run_ids:
        run = store.get_run(run_id)
        assert run is not None and run.n_samples == n_batches * batch
        assert store.samples(run_id)[1].shape[0] == n_batches * batch
    total = n_writers * n_batches * batch
    _, rows = store.samples(shared)
    np.testing.assert_array_equal(rows[:, 0], np.arange(total))
    run = store.get_run(shared)
    assert run is not None and run.n_samples == total
    assert [e.seq for e in store.events(shared)] == list(range(n_writers * n_batches))


CHILD = textwrap.dedent(
    """
    import sys
    from pathlib import Path
    import numpy as np
    sys.path.insert(0, sys.argv[1])
    from server.store import RunStore
    store = RunStore(Path(sys.argv[2]))
    run_id = store.create_run({"child": True})
    store.set_columns(run_id, ["k"] + [f"c{i}" for i in range(39)])
    store.mark_running(run_id)
    print(run_id, flush=True)
    b = 0
    while True:
        rows = np.full((500, 40), float(b))
        rows[:, 0] = np.arange(b * 500, (b + 1) * 500)
        store.append_samples(run_id, b * 500, rows)
        print(b, flush=True)
        b += 1
    """
)


def test_sigkill_mid_write_leaves_consistent_db(tmp_path: Path) -> None:
    path = tmp_path / "runs.db"
    child = subprocess.Popen(
        [sys.executable, "-c", CHILD, str(REPO), str(path)],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        run_id = child.stdout.readline().strip()
        committed = -1
        deadline = time.monotonic() + 120  # only a hang takes this long
        while committed < 20 and time.monotonic() < deadline:
            committed = int(child.stdout.readline())
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    assert committed >= 20
    assert _raw(path, "PRAGMA integrity_check") == [("ok",)]
    with RunStore(path) as s:
        assert s.mark_interrupted() == [run_id]
        run = s.get_run(run_id)
        _, rows = s.samples(run_id)
    assert run is not None and run.status == "interrupted"
    n = rows.shape[0]
    assert n >= (committed + 1) * 500 and n % 500 == 0 and run.n_samples == n
    np.testing.assert_array_equal(rows[:, 0], np.arange(n))
    np.testing.assert_array_equal(rows[:, 1], np.repeat(np.arange(n // 500), 500))


DELETING_CHILD = textwrap.dedent(
    """
    import sys, threading
    from pathlib import Path
    sys.path.insert(0, sys.argv[1])
    from server.store import RunStore
    chunk, done = RunStore._delete_chunk, []

    def paused(self, run_id, rows):
        more = chunk(self, run_id, min(rows, 300))
        done.append(run_id)
        print(len(done), flush=True)
        if len(done) == 3:
            threading.Event().wait()  # killed here, between two chunks
        return more

    RunStore._delete_chunk = paused
    RunStore(Path(sys.argv[2])).delete_run(sys.argv[3])
    """
)


def test_sigkill_mid_delete_hides_the_run_and_the_next_open_finishes_it(tmp_path: Path) -> None:
    path = tmp_path / "runs.db"
    with RunStore(path) as store:
        big, keep, study = _two_runs_and_a_study(store)
    child = subprocess.Popen(
        [sys.executable, "-c", DELETING_CHILD, str(REPO), str(path), big],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert child.stdout is not None
        for expected in ("1", "2", "3"):  # three chunks committed, the fourth never starts
            assert child.stdout.readline().strip() == expected
    finally:
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=30)
    assert child.returncode == -signal.SIGKILL
    assert _raw(path, "PRAGMA integrity_check") == [("ok",)]
    left = _raw(path, f"SELECT MAX(k) FROM samples WHERE run_id = '{big}'")
    assert _count(path, "samples", big) == 1100 and left == [(1099,)]  # the first cycles ...
    assert _raw(path, f"SELECT deleting_at IS NOT NULL FROM runs WHERE id = '{big}'") == [(1,)]
    with RunStore(path) as store:  # ... and the run marked deleting: this finishes it
        assert store.get_run(big) is None
        assert _count(path, "samples", big) == 0
        _kept_intact(store, keep, study)


def test_a_version_3_database_gains_the_delete_mark_and_keeps_everything(tmp_path: Path) -> None:
    from server.store import MIGRATIONS

    path = tmp_path / "v3.db"
    with sqlite3.connect(path) as conn:  # a database written before deletes were marked
        for version in (1, 2, 3):
            for statement in MIGRATIONS[version]:
                conn.execute(statement)
        conn.execute(
            "INSERT INTO runs (id, status, config_json, columns_json, created_at, n_samples)"
            " VALUES (?, ?, ?, ?, ?, ?)",
            ("0" * 32, "finished", "{}", '["k"]', "2025-01-01T00:00:00.000000Z", 1),
        )
        conn.execute(
            'INSERT INTO samples (run_id, k, "values") VALUES (?, ?, ?)',
            ("0" * 32, 0, np.zeros(1).tobytes()),
        )
        conn.execute("PRAGMA user_version = 3")
    with RunStore(path) as s:
        assert [(r.id, r.n_samples) for r in s.list_runs()] == [("0" * 32, 1)]
        assert s.samples("0" * 32)[1].shape == (1, 1)
        assert s._conn().execute("PRAGMA user_version").fetchone() == (SCHEMA_VERSION,)
        assert s.delete_run("0" * 32) and s.list_runs() == []


def test_full_disk_raises_store_full_and_rolls_back(store: RunStore) -> None:
    run_id = _new_run(store)
    store.append_samples(run_id, 0, _rows(100))
    store.append_event(run_id, 0.0, "started")
    conn = store._conn()
    pages = conn.execute("PRAGMA page_count").fetchone()[0]
    conn.execute(f"PRAGMA max_page_count = {pages + 2}")
    with pytest.raises(StoreFullError, match="full") as info:
        store.append_samples(run_id, 100, _rows(5000, k0=100))
    assert isinstance(info.value.__cause__, sqlite3.OperationalError)
    assert not conn.in_transaction
    run = store.get_run(run_id)
    assert run is not None and run.n_samples == 100
    np.testing.assert_array_equal(store.samples(run_id)[1], _rows(100))
    assert len(store.events(run_id)) == 1
    assert conn.execute("PRAGMA integrity_check").fetchone() == ("ok",)
    conn.execute("PRAGMA max_page_count = 1073741823")
    store.append_samples(run_id, 100, _rows(5000, k0=100))  # usable again once space is back
    run = store.get_run(run_id)
    assert run is not None and run.n_samples == 5100


def test_presets_are_saved_listed_refused_twice_and_deleted(store: RunStore) -> None:
    from server.store import PresetExists

    first = store.save_preset("a", "first", {"gain": 0.1})
    store.save_preset("b", "", {"gain": 0.2, "alpha": (0.0, 1.0, 0.0)})
    assert [p.name for p in store.list_presets()] == ["a", "b"]
    assert store.get_preset("b") is not None and store.get_preset("b").config["alpha"] == [0, 1, 0]
    assert store.get_preset("a") == first
    with pytest.raises(PresetExists, match="'a'"):
        store.save_preset("a", "again", {})
    assert store.get_preset("a").description == "first"  # unchanged
    assert store.delete_preset("a") and not store.delete_preset("a")
    assert store.get_preset("a") is None and [p.name for p in store.list_presets()] == ["b"]


def test_a_version_1_database_gains_the_presets_table_and_keeps_its_runs(tmp_path: Path) -> None:
    from server.store import MIGRATIONS

    path = tmp_path / "old.db"
    with sqlite3.connect(path) as conn:  # a database written before presets existed
        for statement in MIGRATIONS[1]:
            conn.execute(statement)
        conn.execute(
            "INSERT INTO runs (id, status, config_json, created_at) VALUES (?, ?, ?, ?)",
            ("0" * 32, "finished", "{}", "2025-01-01T00:00:00.000000Z"),
        )
        conn.execute("PRAGMA user_version = 1")
    with RunStore(path) as s:
        assert [r.id for r in s.list_runs()] == ["0" * 32]
        assert s.list_presets() == []
        s.save_preset("kept", "", {"gain": 0.3})
    with RunStore(path) as s:
        assert s.get_preset("kept") is not None
        assert s._conn().execute("PRAGMA user_version").fetchone() == (SCHEMA_VERSION,)
