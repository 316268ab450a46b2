"""A worker's snapshot publisher: a snapshot is made only when one is written, and every
snapshot that must reach the slots does (the paused cycle, the last one, the images).

The worker runs in this process (its command reader and its main thread as threads of
the test), so ``Cycle.snapshot`` can be counted; it talks through real pipes and writes
real shared slots, as in a worker process. An interval of an hour makes the rate limit
skip every cycle but the first: what is written then is what the guarantees write.
"""

from __future__ import annotations

import multiprocessing
import pickle
import threading
from collections.abc import Iterator
from typing import Any

import pytest

from server.sim.config import RunConfig, preset
from server.sim.cycle import Cycle
from server.sim.resources import SimResources
from server.sim.types import Command, Event, RunResult, Snapshot
from server.workers.pool import DEFAULT_SLOT_CAPACITY
from server.workers.process import RunJob, _Sender, _Worker
from server.workers.slot import SlotPair, SnapshotSlot

TIMEOUT_S = 120.0
"""Safety net of every wait (never reached by a working worker)."""

PERIOD_S = 0.034
"""CASE 3's control period [s]."""

HOUR_S = 3600.0


class _InProcessWorker:
    """A :class:`_Worker` on real pipes and slots, its threads in this process."""

    def __init__(self) -> None:
        ctx = multiprocessing.get_context()
        self.slots = SlotPair.create(ctx, DEFAULT_SLOT_CAPACITY)
        cmd_child, self._cmd = multiprocessing.Pipe(duplex=False)
        self._msg, msg_child = multiprocessing.Pipe(duplex=False)
        self._out = _Sender(msg_child)
        resources = SimResources()
        worker = _Worker(cmd_child, self._out, self.slots, resources)

        def main() -> None:  # as worker_main: the renderer is closed by the thread it served
            try:
                worker.serve()
            finally:
                resources.close()

        self._main = threading.Thread(target=main, name="test-worker-main")
        self._main.start()
        self._jobs = 0

    def submit(self, config: RunConfig, *, image_every: int, interval_s: float) -> int:
        self._jobs += 1
        job = RunJob(
            self._jobs, "t", config, image_every=image_every, snapshot_interval_s=interval_s
        )
        self._cmd.send(("job", job))
        return job.job

    def command(self, job: int, command: Command) -> None:
        self._cmd.send(("command", job, command))

    def next_message(self, kind: str) -> tuple[Any, ...]:
        """The next message of ``kind`` (the others before it are dropped)."""
        while True:
            if not self._msg.poll(TIMEOUT_S):
                raise AssertionError(f"no {kind!r} message within {TIMEOUT_S} s")
            message = self._msg.recv()
            if message[0] == kind:
                return message

    def close(self) -> None:
        self._cmd.send(("exit",))
        self._main.join(TIMEOUT_S)
        self._out.close()


def _read(slot: SnapshotSlot, job: int) -> Snapshot:
    got = slot.read(job)
    assert got is not None, "nothing published"
    snap = pickle.loads(got[1])
    assert isinstance(snap, Snapshot)
    return snap


@pytest.fixture
def worker() -> Iterator[_InProcessWorker]:
    w = _InProcessWorker()
    try:
        yield w
    finally:
        w.close()


@pytest.fixture
def made(monkeypatch: pytest.MonkeyPatch) -> list[int]:
    """The cycle of every snapshot made, in order (``Cycle.snapshot`` counted)."""
    calls: list[int] = []
    original = Cycle.snapshot

    def counted(self: Cycle, parts: Any) -> Snapshot:
        calls.append(parts.k)
        return original(self, parts)

    monkeypatch.setattr(Cycle, "snapshot", counted)
    return calls


def _config(source: str, duration_s: float) -> RunConfig:
    return preset("case3", {"feature_source": source, "pace": "fast", "duration_s": duration_s})


def test_a_worker_makes_a_snapshot_only_for_a_write(
    worker: _InProcessWorker, made: list[int]
) -> None:
    # rate-limited to one write an hour: the first cycle and, at the end, the last
    job = worker.submit(_config("projection", 300 * PERIOD_S), image_every=0, interval_s=HOUR_S)
    result: RunResult = worker.next_message("done")[2]
    n = len(result.rows)
    assert result.status == "finished" and n == 300
    assert made == [0, n - 1]
    assert _read(worker.slots.latest, job).k == n - 1
    # at the usual 10 ms limit: one snapshot per write, however many cycles there were
    writes = worker.slots.latest.seq()
    made.clear()
    job = worker.submit(_config("projection", 300 * PERIOD_S), image_every=0, interval_s=0.01)
    assert worker.next_message("done")[2].status == "finished"
    assert len(made) == worker.slots.latest.seq() - writes
    assert _read(worker.slots.latest, job).k == n - 1


def test_the_image_cycle_skipped_by_the_rate_limit_is_written_at_the_end(
    worker: _InProcessWorker, made: list[int]
) -> None:
    job = worker.submit(_config("vision", 20 * PERIOD_S), image_every=3, interval_s=HOUR_S)
    result: RunResult = worker.next_message("done")[2]
    assert result.status == "finished" and len(result.rows) == 20
    latest, image = _read(worker.slots.latest, job), _read(worker.slots.image, job)
    assert latest.k == 19 and latest.image is None
    assert image.k == 18 and image.image is not None  # the last image cycle, not lost
    assert made == [0, 19, 18]  # cycle 0 is both slots' first, made once


def test_a_paused_run_shows_its_last_cycle_and_image(
    worker: _InProcessWorker, made: list[int]
) -> None:
    job = worker.submit(_config("vision", HOUR_S), image_every=3, interval_s=HOUR_S)
    while worker.next_message("progress")[2] < 5:  # a few cycles, images among them
        pass
    worker.command(job, Command("pause"))
    pause: Event = worker.next_message("event")[2]
    assert pause.kind == "pause"
    n = round(pause.t_s / PERIOD_S)  # the pause acts at cycle n: n cycles ran
    assert n >= 5
    latest, image = _read(worker.slots.latest, job), _read(worker.slots.image, job)
    assert latest.k == n - 1
    assert image.image is not None and image.k == (n - 1) // 3 * 3
    worker.command(job, Command("stop"))
    result: RunResult = worker.next_message("done")[2]
    assert result.status == "stopped" and len(result.rows) == n
    assert _read(worker.slots.latest, job).k == n - 1
    # made: the first cycle, the paused one and its last image (once each), nothing more
    expected = [0]
    for k in (n - 1, (n - 1) // 3 * 3):
        if k not in expected:
            expected.append(k)
    assert made == expected
