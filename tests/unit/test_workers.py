"""Runs in worker processes: same rows as in-process, commands, snapshots, a killed worker.

One warm pool serves the whole module (starting a worker costs about a second); no
verdict depends on timing: waits are for states, with generous timeouts as a net only.
"""

from __future__ import annotations

import os
import pickle
import signal
import time
from collections.abc import Iterator

import numpy as np
import pytest

from server.export import to_csv_bytes
from server.sim.config import preset
from server.sim.summary import RunSummary
from server.sim.types import Command, Snapshot
from server.workers import RunHooks, WorkerPool, execute_run, exit_reason, run_to_result
from server.workers.slot import SlotPair

TIMEOUT_S = 120.0
"""Safety net of every wait (never reached on a working pool)."""


def _config(**overrides: object):
    base: dict[str, object] = {
        "feature_source": "projection",
        "duration_s": 1.0,
        "target": {"schedule": {"kind": "steps", "steps": [{"t_s": 0.2, "offset_px": [-20.0]}]}},
    }
    base.update(overrides)
    return preset("case3", base)


def _until(predicate, what: str) -> None:
    deadline = time.monotonic() + TIMEOUT_S
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


@pytest.fixture(scope="module")
def pool() -> Iterator[WorkerPool]:
    with WorkerPool(1) as p:
        yield p


class _Batches:
    """Collects the sample batches a run sends (as the manager stores them)."""

    def __init__(self) -> None:
        self.batches: list[tuple[int, np.ndarray]] = []

    def __call__(self, first_k: int, rows: np.ndarray) -> None:
        self.batches.append((first_k, rows))

    def rows(self) -> np.ndarray:
        ks = [k for k, _ in self.batches]
        sizes = [len(r) for _, r in self.batches]
        assert ks == [sum(sizes[:i]) for i in range(len(sizes))], "batches out of order"
        return np.concatenate([r for _, r in self.batches])


@pytest.mark.parametrize("source", ["projection", "vision"])
def test_a_run_in_a_worker_gives_the_in_process_csv_bit_for_bit(
    pool: WorkerPool, source: str
) -> None:
    config = _config(feature_source=source, noise_px=0.5, seed=7)
    local = execute_run(config, warm=False)  # a fresh model and renderer, in this process
    assert to_csv_bytes(local.columns, execute_run(config).rows) == to_csv_bytes(
        local.columns, local.rows
    )  # and this thread's kept ones give the same
    for _ in range(2):  # the second run reuses the warm worker
        batches = _Batches()
        handle = pool.submit("r", config, hooks=RunHooks(on_samples=batches))
        result = handle.result(TIMEOUT_S)
        assert result.status == "finished", result.reason
        expected = to_csv_bytes(local.columns, local.rows)
        assert to_csv_bytes(result.columns, result.rows) == expected
        assert to_csv_bytes(handle.columns, batches.rows()) == expected
        assert _same_numbers(result.summary, local.summary)


def _same_numbers(sa: RunSummary, sb: RunSummary) -> bool:
    """Summaries agree except for wall-clock timing."""
    a, b = sa.model_dump(), sb.model_dump()
    timing = ("wall", "period", "realtime_factor")
    keys = {k for k in a.keys() | b.keys() if not any(t in k for t in timing)}
    return all(a.get(k) == b.get(k) for k in keys)


def test_summary_numbers_match_in_process(pool: WorkerPool) -> None:
    config = _config()
    local = run_to_result(config)
    remote = pool.submit("s", config).result(TIMEOUT_S)
    assert _same_numbers(remote.summary, local.summary)


def test_commands_reach_the_worker_and_act_at_a_cycle_boundary(pool: WorkerPool) -> None:
    events = []
    handle = pool.submit(
        "c", _config(duration_s=3600.0), hooks=RunHooks(on_event=events.append), image_every=1
    )
    handle.pause()
    _until(lambda: handle.paused, "the pause to be applied")
    snap = handle.snapshot()
    handle.set({"gain": 0.2})
    _until(lambda: len(events) >= 2, "the set event")
    assert handle.snapshot() is handle.snapshot()  # the same object until a newer one
    handle.stop()
    result = handle.result(TIMEOUT_S)
    assert result.status == "stopped"
    assert [e.kind for e in result.events] == ["pause", "set", "stop"]
    assert [e.kind for e in events] == ["pause", "set", "stop"]
    assert result.events[1].payload == {"gain": 0.2}
    n = len(result.rows)
    # every command acts at the cycle after the last recorded one: row n
    assert [e.t_s for e in result.events] == pytest.approx([n * 0.034] * 3)
    # the paused run's snapshot is its last cycle (published even under the rate limit)
    if n > 0:
        assert isinstance(snap, Snapshot) and snap.k == n - 1
        image = handle.image_snapshot()
        assert image is None or image.k <= n - 1


def test_a_rejected_change_is_recorded_and_the_run_goes_on(pool: WorkerPool) -> None:
    # given before the run reaches the worker: its 15 cycles cannot end before it arrives
    handle = pool.prepare("x", _config(duration_s=0.5))
    handle.set({"gain": -1.0})
    pool.start(handle)
    result = handle.result(TIMEOUT_S)
    assert result.status == "finished"
    assert [e.kind for e in result.events] == ["rejected"]
    assert "gain" in result.events[0].payload["error"]


def test_runs_wait_for_a_busy_worker_in_order(pool: WorkerPool) -> None:
    handles = [pool.submit(f"q{i}", _config(duration_s=0.3)) for i in range(3)]
    results = [h.result(TIMEOUT_S) for h in handles]
    assert [r.status for r in results] == ["finished"] * 3
    assert len({h.pid for h in handles}) == 1  # one worker took them one after another


def test_a_stop_sent_before_the_run_starts_is_not_lost(pool: WorkerPool) -> None:
    handle = pool.submit("early", _config(duration_s=3600.0))
    handle.stop()
    result = handle.result(TIMEOUT_S)
    assert result.status == "stopped"
    assert [e.kind for e in result.events] == ["stop"]


def test_kill_9_fails_the_run_with_a_reason_and_the_worker_is_replaced(
    pool: WorkerPool,
) -> None:
    done = []
    handle = pool.submit(
        "k", _config(duration_s=3600.0), hooks=RunHooks(on_done=done.append), return_rows=False
    )
    assert handle.wait_started(TIMEOUT_S)
    pid = handle.pid
    assert pid is not None
    os.kill(pid, signal.SIGKILL)
    result = handle.result(TIMEOUT_S)
    assert result.status == "failed"
    assert result.reason == "worker process died: signal 9 (SIGKILL)"
    assert done == [result]
    again = pool.submit("after", _config(duration_s=0.3))
    assert again.result(TIMEOUT_S).status == "finished"
    assert again.pid != pid
    assert pid not in pool.pids()


def test_results_pickle_for_other_processes() -> None:
    result = run_to_result(_config(duration_s=0.2))
    back = pickle.loads(pickle.dumps(result))
    assert back.status == result.status
    assert back.rows.tobytes() == result.rows.tobytes()


def test_exit_reasons_name_the_signal_or_code() -> None:
    assert exit_reason(-9) == "worker process died: signal 9 (SIGKILL)"
    assert exit_reason(1) == "worker process died: exit code 1"
    assert exit_reason(None) == "worker process stopped responding"


def test_a_slot_keeps_only_the_latest_payload_of_its_tag() -> None:
    import multiprocessing as mp

    pair = SlotPair.create(mp.get_context("spawn"), capacity=16)
    slot = pair.latest
    assert slot.read(tag=1) is None
    assert slot.write(1, b"first")
    assert slot.write(1, b"second")
    seq, payload = slot.read(tag=1) or (0, b"")
    assert (seq, payload) == (2, b"second")
    assert slot.read(tag=1, newer_than=seq) is None  # nothing newer
    assert slot.read(tag=2) is None  # another job's payload is not this one's
    assert not slot.write(1, b"x" * 17)  # too large: refused, the old one stays
    assert pair.image.read(tag=1) is None  # the two slots are separate


def test_a_pool_that_is_closed_refuses_runs() -> None:
    p = WorkerPool(0)
    p.close()
    with pytest.raises(RuntimeError, match="closed"):
        p.submit("late", _config())


def test_commands_before_the_first_cycle_use_the_submitted_config(pool: WorkerPool) -> None:
    handle = pool.prepare("g", _config(duration_s=0.5))
    handle.submit(Command("set", {"gain": 0.1}))
    pool.start(handle)
    result = handle.result(TIMEOUT_S)
    assert [e.kind for e in result.events] == ["set"]


def test_commands_given_before_the_run_reached_a_worker_act_at_its_first_cycle(
    pool: WorkerPool,
) -> None:
    # they travel with the job: in the run's inbox before the worker's main thread starts
    # it, so that even a run of one cycle applies them (sent after the job, the worker's
    # command reader could hand them over only once the run had ended)
    for _ in range(5):
        handle = pool.prepare("one", _config(duration_s=0.034))  # one cycle
        handle.set({"gain": 0.2})
        handle.pause()
        pool.start(handle)
        _until(lambda h=handle: h.paused or h.done(), "the pause (or the end)")
        assert handle.paused, "the run ended before its commands reached it"
        handle.stop()
        result = handle.result(TIMEOUT_S)
        assert [(e.kind, e.t_s) for e in result.events] == [
            ("set", 0.0),
            ("pause", 0.0),
            ("stop", 0.0),
        ]
        assert result.status == "stopped" and len(result.rows) == 0
