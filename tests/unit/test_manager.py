"""The run manager: scheduling, live changes, stops, failures, crash recovery, concurrency."""

from __future__ import annotations

import contextlib
import os
import random
import signal
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pydantic import ValidationError

from server import manager as manager_module
from server.manager import (
    LimitExceeded,
    QueueFull,
    RunAlreadyPaused,
    RunManager,
    RunNotFound,
    RunNotPaused,
    RunNotRunning,
    RunStillActive,
)
from server.sim import cycle as cycle_module
from server.sim import run as run_module
from server.sim.columns import sample_columns
from server.sim.config import RunConfig, preset
from server.sim.types import TERMINAL_STATUSES, RunStatus
from server.store import RunStore, StoreFullError
from server.workers.inline import InlinePool
from tests.support.live_server import wait_for

ENDED = TERMINAL_STATUSES
TIMEOUT_S = 120.0
"""The safety bound of every wait (and of a shutdown that asserts its runs stopped): only a
hang reaches it, never a busy machine."""


def quick(duration_s: float = 1.0, **overrides: Any) -> RunConfig:
    """A short case-3 run on the projection source, as fast as possible."""
    base: dict[str, Any] = {
        "feature_source": "projection",
        "pace": "fast",
        "duration_s": duration_s,
    }
    return preset("case3", base | overrides)


@pytest.fixture
def manager(store: RunStore) -> Iterator[RunManager]:
    m = RunManager(store, max_parallel=2, max_queue=4, flush_every_s=0.1)
    m.start()
    yield m
    m.shutdown(timeout_s=TIMEOUT_S)


def wait_all(manager: RunManager, ids: list[str], timeout_s: float = TIMEOUT_S) -> None:
    """Wait for the runs to end; the timeout only catches a hang."""
    for run_id in ids:
        assert manager.wait(run_id, timeout_s), f"run {run_id} did not end"


def test_a_run_is_stored_with_the_columns_of_the_cli(manager: RunManager, store: RunStore) -> None:
    config = quick(1.0)
    run_id = manager.submit(config, preset="case3")
    wait_all(manager, [run_id])
    rec = store.get_run(run_id)
    assert rec is not None
    assert (rec.status, rec.reason, rec.preset) == ("finished", None, "case3")
    assert rec.columns == tuple(sample_columns(config))
    assert rec.n_samples == config.n_cycles
    cols, rows = store.samples(run_id)
    np.testing.assert_array_equal(rows[:, cols.index("k")], np.arange(config.n_cycles))
    assert rec.summary is not None and rec.summary["n_samples"] == config.n_cycles
    assert rec.started_at is not None and rec.ended_at is not None
    assert not manager.is_active(run_id) and manager.snapshot(run_id) is None


def test_a_live_change_is_applied_at_a_cycle_and_recorded(
    manager: RunManager, store: RunStore
) -> None:
    run_id = manager.submit(quick(60.0))
    manager.pause(run_id)
    new = manager.patch(run_id, {"gain": 0.1, "alpha": [0.0, 0.0, 1.0]})
    assert new.gain == 0.1 and new.alpha == (0.0, 0.0, 1.0)
    assert manager.current_config(run_id) == new
    with pytest.raises(ValidationError, match="gain"):
        manager.patch(run_id, {"gain": -1.0})
    with pytest.raises(ValueError, match="duration_s: cannot be changed"):
        manager.patch(run_id, {"duration_s": 1.0})
    manager.resume(run_id)
    manager.stop(run_id)
    manager.stop(run_id)  # a second stop before the cycle boundary adds nothing
    wait_all(manager, [run_id])
    kinds = [(e.kind, e.payload) for e in store.events(run_id)]
    assert kinds == [
        ("pause", {}),
        ("set", {"gain": 0.1, "alpha": [0.0, 0.0, 1.0]}),
        ("resume", {}),
        ("stop", {}),
    ]
    rec = store.get_run(run_id)
    assert rec is not None and (rec.status, rec.reason) == ("stopped", "stopped by request")
    with pytest.raises(RunNotRunning, match="stopped, not running"):
        manager.patch(run_id, {"gain": 0.2})
    with pytest.raises(RunNotRunning):
        manager.stop(run_id)
    with pytest.raises(RunNotFound):
        manager.patch("0" * 32, {"gain": 0.2})


def test_queued_runs_stop_at_once_and_the_queue_is_bounded(store: RunStore) -> None:
    manager = RunManager(store, max_parallel=1, max_queue=1)
    manager.start()
    try:
        first = manager.submit(quick(60.0))
        manager.pause(first)
        second = manager.submit(quick(1.0))
        assert manager.counts() == {"queued": 1, "running": 1, "running_realtime": 0}
        with pytest.raises(QueueFull, match="queue is full"):
            manager.submit(quick(1.0))
        rec = store.get_run(second)
        assert rec is not None and rec.status == "queued"
        with pytest.raises(RunNotRunning, match="queued"):
            manager.patch(second, {"gain": 0.1})
        manager.stop(second)
        rec = store.get_run(second)
        assert rec is not None
        assert (rec.status, rec.reason) == ("stopped", "stopped before it started")
        with pytest.raises(RunStillActive):
            manager.delete(first)
        manager.stop(first)
        wait_all(manager, [first])
        manager.delete(first)
        assert store.get_run(first) is None
        with pytest.raises(RunNotFound):
            manager.delete(first)
    finally:
        manager.shutdown()


def test_a_run_just_asked_to_stop_is_deleted_once_it_has_ended(
    manager: RunManager, store: RunStore
) -> None:
    # a client's "stop, then delete": the delete waits for the stop (the next cycle) to end
    # the run instead of a 409 'still active: stop it first' right after the stop
    run_id = manager.submit(quick(600.0))
    wait_for(lambda: manager.snapshot(run_id) is not None, TIMEOUT_S, "its first cycle")
    manager.pause(run_id)  # a paused run ends at a stop too
    manager.stop(run_id)
    manager.delete(run_id)
    assert store.get_run(run_id) is None and not manager.is_active(run_id)


def test_limits_refuse_long_runs_naming_the_field(store: RunStore) -> None:
    manager = RunManager(store, max_duration_s=10.0, max_samples=100)
    manager.start()
    try:
        with pytest.raises(LimitExceeded, match="duration_s: 20 s is longer") as exc:
            manager.submit(quick(20.0))
        assert exc.value.field == "duration_s"
        with pytest.raises(LimitExceeded, match="limit of 100 samples"):
            manager.submit(quick(5.0))  # 147 cycles
        assert store.list_runs() == []
    finally:
        manager.shutdown()


def test_one_realtime_run_at_a_time_and_fast_runs_up_to_max_parallel(store: RunStore) -> None:
    manager = RunManager(store, max_parallel=2, max_queue=8)
    manager.start()
    try:
        # the first realtime run is paused (a run of 0.3 s could end while the others are
        # submitted, and the second would take its place): it runs until it is stopped
        realtime = [manager.submit(quick(60.0, pace="realtime"))]
        manager.pause(realtime[0])
        realtime.append(manager.submit(quick(0.3, pace="realtime")))
        fast = [manager.submit(quick(60.0)) for _ in range(3)]
        for run_id in fast[:2]:
            manager.pause(run_id)
        assert manager.counts() == {"queued": 2, "running": 3, "running_realtime": 1}
        assert manager.live_run_id() == realtime[0]
        assert manager.current_config(realtime[1]) is None  # queued behind it
        manager.stop(realtime[0])
        wait_all(manager, realtime)
        assert manager.is_active(fast[2]) and manager.current_config(fast[2]) is None
        manager.stop(fast[0])
        wait_all(manager, fast[:1])
        # the freed slot goes to it
        wait_for(
            lambda: manager.current_config(fast[2]) is not None,
            TIMEOUT_S,
            "the queued run to start",
        )
        for run_id in fast[1:]:
            manager.stop(run_id)
        wait_all(manager, fast)
    finally:
        manager.shutdown(TIMEOUT_S)
    a, b = (store.get_run(r) for r in realtime)
    assert a is not None and b is not None and (a.status, b.status) == ("stopped", "finished")
    assert a.ended_at is not None and b.started_at is not None and a.ended_at <= b.started_at
    # realtime pacing: 0.3 s of simulated time took at least 0.3 s of wall time (a busy
    # machine only makes it slower; the pacing itself: test_run on a fake clock)
    assert b.summary is not None and 0.0 < b.summary["realtime_factor"] <= 1.0 + 1e-3
    first, third = store.get_run(fast[0]), store.get_run(fast[2])
    assert first is not None and third is not None and third.status == "stopped"
    assert first.ended_at is not None and third.started_at is not None
    assert first.ended_at <= third.started_at


def test_status_changes_reach_subscribers_in_order(manager: RunManager) -> None:
    seen: list[tuple[str, str]] = []
    manager.subscribe(lambda run_id, status: seen.append((run_id, status)))

    def broken(run_id: str, status: str) -> None:
        raise ZeroDivisionError

    manager.subscribe(broken)  # a broken subscriber changes nothing
    ids = [manager.submit(quick(0.5)) for _ in range(3)]
    wait_all(manager, ids)
    # the run's thread delivers its end to the subscribers just after ``wait`` returns
    wait_for(lambda: sum(s == "finished" for _, s in seen) == 3, TIMEOUT_S, "three ends delivered")
    for run_id in ids:
        assert [s for r, s in seen if r == run_id] == ["queued", "running", "finished"]


@pytest.fixture
def inline_manager(store: RunStore) -> Iterator[RunManager]:
    """Runs in threads of this process: a patched simulation reaches them (not a worker's)."""
    m = RunManager(store, max_parallel=2, max_queue=4, flush_every_s=0.1, pool=InlinePool())
    m.start()
    yield m
    m.shutdown(timeout_s=TIMEOUT_S)


def test_a_crash_inside_a_cycle_fails_the_run_and_keeps_its_data(
    inline_manager: RunManager, store: RunStore, monkeypatch: pytest.MonkeyPatch
) -> None:
    manager = inline_manager
    original = cycle_module.Cycle.step

    def step(self: Any, k: int, row: Any, *, want_image: bool) -> Any:
        if k == 7:
            raise RuntimeError("boom")
        return original(self, k, row, want_image=want_image)

    monkeypatch.setattr(cycle_module.Cycle, "step", step)
    run_id = manager.submit(quick(1.0))
    wait_all(manager, [run_id])
    rec = store.get_run(run_id)
    assert rec is not None and rec.status == "failed"
    assert rec.reason == "internal error at cycle 7: RuntimeError: boom"
    assert rec.n_samples == 7


def test_an_exception_escaping_the_run_never_kills_the_manager(
    inline_manager: RunManager, store: RunStore, monkeypatch: pytest.MonkeyPatch
) -> None:
    manager = inline_manager

    def explode(self: Any) -> Any:
        raise MemoryError("out of memory")

    monkeypatch.setattr(run_module.ServoRun, "execute", explode)
    bad = manager.submit(quick(0.5))
    wait_all(manager, [bad])
    rec = store.get_run(bad)
    assert rec is not None and rec.status == "failed"
    assert rec.reason == "internal error: MemoryError: out of memory"
    monkeypatch.undo()
    good = manager.submit(quick(0.5))
    wait_all(manager, [good])
    assert store.get_run(good).status == "finished"  # type: ignore[union-attr]


def test_a_full_disk_ends_the_run_failed_with_a_clear_reason(
    manager: RunManager, store: RunStore, monkeypatch: pytest.MonkeyPatch
) -> None:
    calls = {"n": 0}
    original = store.append_samples

    def append(run_id: str, first_k: int, rows: np.ndarray) -> None:
        calls["n"] += 1
        if calls["n"] > 1:
            raise StoreFullError("run store is full")
        original(run_id, first_k, rows)

    monkeypatch.setattr(store, "append_samples", append)
    run_id = manager.submit(quick(60.0))
    wait_all(manager, [run_id])
    rec = store.get_run(run_id)
    assert rec is not None and rec.status == "failed"
    assert rec.reason == "storing the run failed: StoreFullError: run store is full"
    assert rec.n_samples > 0  # the first batch is kept


def test_start_marks_runs_left_active_interrupted_with_their_data(tmp_path: Path) -> None:
    path = tmp_path / "runs.sqlite3"
    with RunStore(path) as old:
        config = quick(1.0)
        run_id = old.create_run(config.model_dump(mode="json"), status="running")
        old.set_columns(run_id, sample_columns(config))
        old.append_samples(run_id, 0, np.ones((5, len(sample_columns(config)))))
        queued = old.create_run(config.model_dump(mode="json"))
    with RunStore(path) as store:
        manager = RunManager(store)
        seen: list[tuple[str, str]] = []
        manager.subscribe(lambda r, s: seen.append((r, s)))
        manager.start()
        manager.shutdown()
        rec = store.get_run(run_id)
        assert rec is not None and rec.status == "interrupted" and rec.n_samples == 5
        assert store.get_run(queued).status == "interrupted"  # type: ignore[union-attr]
        assert seen == [(run_id, "interrupted"), (queued, "interrupted")]


def test_shutdown_stops_running_and_queued_runs(store: RunStore) -> None:
    manager = RunManager(store, max_parallel=1)
    manager.start()
    running = manager.submit(quick(600.0))
    queued = manager.submit(quick(1.0))
    manager.shutdown(timeout_s=TIMEOUT_S)
    a, b = store.get_run(running), store.get_run(queued)
    assert a is not None and (a.status, a.reason) == ("stopped", "stopped: the server shut down")
    assert b is not None and b.status == "stopped" and "before the run started" in str(b.reason)
    with pytest.raises(RuntimeError, match="not accepting"):
        manager.submit(quick(1.0))


def test_run_threads_release_their_store_connections(manager: RunManager) -> None:
    ids = [manager.submit(quick(0.2)) for _ in range(4)]
    wait_all(manager, ids)
    before = len(os.listdir("/proc/self/fd"))
    for _ in range(3):
        ids = [manager.submit(quick(0.2)) for _ in range(4)]
        wait_all(manager, ids)
    # a run thread closes its connection just after its run ends: wait for that, not a time
    wait_for(
        lambda: len(os.listdir("/proc/self/fd")) <= before + 2, TIMEOUT_S, "the descriptors freed"
    )


def test_concurrent_submit_patch_stop_leave_consistent_state(store: RunStore) -> None:
    manager = RunManager(store, max_parallel=2, max_queue=6, flush_every_s=0.05)
    manager.start()
    running_now: list[int] = []
    lock = threading.Lock()
    active: set[str] = set()

    def track(run_id: str, status: str) -> None:
        with lock:
            if status == "running":
                active.add(run_id)
            elif status in ENDED:
                active.discard(run_id)
            running_now.append(len(active))

    manager.subscribe(track)
    ids: list[str] = []
    errors: list[BaseException] = []

    def client(seed: int) -> None:
        rng = random.Random(seed)
        try:
            for _ in range(12):
                action = rng.choice(["submit", "submit", "patch", "stop", "pause", "resume"])
                with lock:
                    known = list(ids)
                try:
                    if action == "submit" or not known:
                        run_id = manager.submit(quick(rng.choice([0.3, 2.0, 20.0])))
                        with lock:
                            ids.append(run_id)
                    elif action == "patch":
                        manager.patch(rng.choice(known), {"gain": rng.uniform(0.01, 0.1)})
                    elif action == "stop":
                        manager.stop(rng.choice(known))
                    elif action == "pause":
                        manager.pause(rng.choice(known))
                    else:
                        manager.resume(rng.choice(known))
                except (QueueFull, RunNotRunning, RunAlreadyPaused, RunNotPaused):
                    pass
                time.sleep(rng.uniform(0.0, 0.02))
        except BaseException as exc:  # pragma: no cover - reported below
            errors.append(exc)

    threads = [threading.Thread(target=client, args=(i,)) for i in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    for run_id in ids:
        with contextlib.suppress(RunNotRunning):
            manager.stop(run_id)
    wait_all(manager, ids)
    manager.shutdown()
    assert manager.counts() == {"queued": 0, "running": 0, "running_realtime": 0}
    assert max(running_now) <= 2
    for run_id in ids:
        rec = store.get_run(run_id)
        assert rec is not None and rec.status in {"finished", "stopped"}, rec
        _, rows = store.samples(run_id)
        assert rows.shape[0] == rec.n_samples
        if rec.n_samples:
            np.testing.assert_array_equal(rows[:, 0], np.arange(rec.n_samples))
        kinds = [e.kind for e in store.events(run_id)]
        assert "stop" not in kinds[:-1]  # one stop at most, and nothing after it
        toggles = [k for k in kinds if k in ("pause", "resume")]
        assert toggles == ["pause", "resume"] * (len(toggles) // 2) + ["pause"] * (
            len(toggles) % 2
        )  # never two pauses (or resumes) in a row
        if rec.status == "finished":
            config = RunConfig.model_validate(rec.config)
            assert rec.n_samples == config.n_cycles


def test_pausing_a_paused_run_is_refused_and_records_one_event(
    manager: RunManager, store: RunStore
) -> None:
    run_id = manager.submit(quick(60.0))
    with pytest.raises(RunNotPaused, match="not paused") as not_paused:
        manager.resume(run_id)
    assert not_paused.value.problem == "run_not_paused"
    manager.pause(run_id)
    assert manager.is_paused(run_id)  # as asked, before the next cycle applies it
    with pytest.raises(RunAlreadyPaused, match="paused already") as again:
        manager.pause(run_id)
    assert (again.value.problem, again.value.status) == ("run_already_paused", "running")
    manager.resume(run_id)
    assert not manager.is_paused(run_id)
    manager.stop(run_id)
    wait_all(manager, [run_id])
    assert [e.kind for e in store.events(run_id)] == ["pause", "resume", "stop"]
    with pytest.raises(RunNotRunning) as ended:
        manager.pause(run_id)
    assert ended.value.status is RunStatus.STOPPED


class _OwnedLock:
    """A lock that knows its holder (the manager's state lock, watched by the tests)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.owner: int | None = None

    def __enter__(self) -> _OwnedLock:
        self._lock.acquire()
        self.owner = threading.get_ident()
        return self

    def __exit__(self, *exc: object) -> None:
        self.owner = None
        self._lock.release()

    def held_here(self) -> bool:
        return self.owner == threading.get_ident()


class _WatchedStore:
    """Delegates to a RunStore; records any call made while the caller holds ``lock``."""

    def __init__(self, store: RunStore, lock: _OwnedLock) -> None:
        self._store, self._lock = store, lock
        self.under_lock: list[str] = []
        self.calls: set[str] = set()

    def __getattr__(self, name: str) -> Any:
        attr = getattr(self._store, name)
        if not callable(attr):
            return attr

        def call(*args: Any, **kwargs: Any) -> Any:
            self.calls.add(name)
            if self._lock.held_here():
                self.under_lock.append(name)
            return attr(*args, **kwargs)

        return call


def test_the_manager_never_calls_the_store_under_its_lock(store: RunStore) -> None:
    lock = _OwnedLock()
    watched = _WatchedStore(store, lock)
    manager = RunManager(watched, max_parallel=1, max_queue=2, flush_every_s=0.05)  # type: ignore[arg-type]
    manager._lock = lock  # type: ignore[assignment]
    manager.start()
    try:
        a = manager.submit(quick(60.0))
        b = manager.submit(quick(0.3))
        manager.pause(a)
        manager.patch(a, {"gain": 0.1})
        with pytest.raises(RunNotRunning):
            manager.patch(b, {"gain": 0.1})  # queued: the store names its status
        with pytest.raises(RunNotFound):
            manager.pause("0" * 32)
        manager.stop(a)  # b starts when a ends
        wait_all(manager, [a, b])
        c = manager.submit(quick(60.0))
        manager.stop(c)
        manager.delete(b)
        d = manager.submit(quick(60.0))
        e = manager.submit(quick(60.0))  # queued behind d
    finally:
        manager.shutdown(TIMEOUT_S)
    assert watched.calls >= {
        "mark_interrupted", "create_run", "set_columns", "mark_running", "finish_run",
        "get_run", "delete_run", "append_samples", "append_event",
    }  # fmt: skip
    assert watched.under_lock == []
    for run_id, reason in ((d, "the server shut down"), (e, "before the run started")):
        rec = store.get_run(run_id)
        assert rec is not None and rec.status == "stopped" and reason in str(rec.reason)


class _BlockingStore(RunStore):
    """A RunStore whose chosen method, on its first call, waits for ``release`` (a slow disk)."""

    def __init__(self, path: Path, method: str) -> None:
        super().__init__(path)
        self.method = method
        self.entered = threading.Event()
        self.release = threading.Event()
        self.args: tuple[Any, ...] = ()
        self.kwargs: dict[str, Any] = {}

    def _block(self, name: str, args: tuple[Any, ...], kwargs: dict[str, Any]) -> None:
        if name == self.method and not self.entered.is_set():
            self.args, self.kwargs = args, kwargs
            self.entered.set()
            assert self.release.wait(TIMEOUT_S), "the test never released the store"

    def create_run(self, *args: Any, **kwargs: Any) -> str:
        self._block("create_run", args, kwargs)
        return super().create_run(*args, **kwargs)

    def finish_run(self, *args: Any, **kwargs: Any) -> None:
        self._block("finish_run", args, kwargs)
        super().finish_run(*args, **kwargs)


def test_a_slow_submit_blocks_no_other_caller_and_its_run_is_active(tmp_path: Path) -> None:
    store = _BlockingStore(tmp_path / "runs.sqlite3", "create_run")
    manager = RunManager(store, max_parallel=1)
    manager.start()
    try:
        result: dict[str, str] = {}
        submitter = threading.Thread(target=lambda: result.update(id=manager.submit(quick(0.3))))
        submitter.start()
        assert store.entered.wait(TIMEOUT_S)
        run_id = store.kwargs["run_id"]
        # the state lock is free: these answer while the store write is stuck
        assert manager.counts() == {"queued": 1, "running": 0, "running_realtime": 0}
        assert manager.is_active(run_id) and manager.live_run_id() is None
        with pytest.raises(RunStillActive):
            manager.delete(run_id)  # its row is being created: not deletable
        manager.stop(run_id)  # stopped before its row exists: submit ends it once stored
        store.release.set()
        submitter.join(TIMEOUT_S)
        assert result["id"] == run_id
        assert manager.wait(run_id, TIMEOUT_S)
        rec = store.get_run(run_id)
        assert rec is not None
        assert (rec.status, rec.reason) == ("stopped", "stopped before it started")
    finally:
        store.release.set()
        manager.shutdown()
        store.close()


def test_a_run_whose_end_is_being_stored_cannot_be_deleted(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    # the delete waits for an end being stored; the held store never lets it end, so the
    # wait is cut short (the real 30 s would only make this test 30 s long)
    monkeypatch.setattr(manager_module, "ENDING_WAIT_S", 0.2)
    store = _BlockingStore(tmp_path / "runs.sqlite3", "finish_run")
    manager = RunManager(store, max_parallel=1, max_queue=2)
    manager.start()
    try:
        first = manager.submit(quick(0.3))
        queued = manager.submit(quick(0.3))
        assert store.entered.wait(TIMEOUT_S)  # first's end is being written
        assert store.args[0] == first
        assert manager.is_active(first) and manager.is_active(queued)
        with pytest.raises(RunStillActive):
            manager.delete(first)
        manager.stop(queued)  # waits for nothing of first's: the lock is free
        assert manager.counts()["queued"] == 0
        store.release.set()
        assert manager.wait(first, TIMEOUT_S) and manager.wait(queued, TIMEOUT_S)
        manager.delete(first)
        assert store.get_run(first) is None
        rec = store.get_run(queued)
        assert rec is not None and rec.status == "stopped"
    finally:
        store.release.set()
        manager.shutdown()
        store.close()


def test_a_killed_worker_fails_its_run_with_the_reason_and_the_manager_goes_on(
    manager: RunManager, store: RunStore
) -> None:
    run_id = manager.submit(quick(3600.0))
    # it runs: its worker has published a cycle
    wait_for(lambda: manager.snapshot(run_id) is not None, TIMEOUT_S, "the run to start")
    entry = manager._active[run_id]
    pid = entry.run.pid
    assert pid is not None and pid != os.getpid()  # the loop is in another process
    os.kill(pid, signal.SIGKILL)
    wait_all(manager, [run_id], timeout_s=TIMEOUT_S)
    rec = store.get_run(run_id)
    assert rec is not None and rec.status == "failed"
    assert rec.reason == "worker process died: signal 9 (SIGKILL)"
    assert rec.summary is None
    again = manager.submit(quick(0.5))  # a new worker took the dead one's place
    wait_all(manager, [again], timeout_s=TIMEOUT_S)
    assert store.get_run(again).status == "finished"  # type: ignore[union-attr]
