"""The worker process: its entry point and what it says to the server process.

A worker runs one run at a time in its main thread (which then owns the run's MuJoCo
model, data and renderer). Its other two threads only move messages:

- the *command reader* receives jobs and commands from the parent's pipe; a job's
  :class:`ServoRun` is built on arrival, so that commands sent right after it reach its
  inbox even before it starts; end of file (the parent died) stops the run and the worker.
- the *sender* sends what the run reports (sample batches, events, progress, the result)
  up the other pipe in order, so the control loop never waits on the pipe or the parent.

The worker keeps one :class:`SimResources` (the compiled model, the renderer): it warms
them up before it reports ready, and every run reuses them.

Snapshots do not go through a pipe: they are written to the worker's shared
:class:`SlotPair` (latest wins), at most every ``snapshot_interval_s``; the run makes a
snapshot only when one is written.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import pickle
import queue
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.connection import Connection
from typing import Any

import numpy as np

from server.sim.config import RunConfig
from server.sim.cycle import CAMERA
from server.sim.resources import SimResources
from server.sim.run import ServoRun
from server.sim.summary import RunSummary
from server.sim.types import Command, Event, RunResult, RunStatus
from server.workers.execute import RunHooks, build_run
from server.workers.slot import SlotPair

__all__ = ["RunJob", "prepare_job", "worker_main"]

log = logging.getLogger(__name__)

PROGRESS_EVERY_S = 0.2
"""Wall-clock interval of progress messages from a worker [s]."""


@dataclass(frozen=True)
class RunJob:
    """What the parent asks a worker to run.

    Attributes:
        job: pool-wide job number (> 0); it tags the job's messages and snapshots.
        run_id: the caller's id of the run (for logs).
        config: the run configuration.
        image_every: attach the hand image to every N-th snapshot (0: never).
        flush_every_s: wall-clock interval of sample batches [s].
        return_rows: send every row back with the result (else the result's rows are
            empty and the rows arrive only as sample batches).
        snapshot_interval_s: least wall time between two published snapshots [s].
        commands: commands sent to the run before it was given to the worker; they are in
            its inbox before its first cycle (sent as messages after the job, they could
            reach it only after some cycles, or after the end of a short run).
    """

    job: int
    run_id: str
    config: RunConfig
    image_every: int = 0
    flush_every_s: float = 0.5
    return_rows: bool = True
    snapshot_interval_s: float = 0.01
    commands: tuple[Command, ...] = ()


class _Sender:
    """Sends messages up the pipe from its own thread, in order; ``put`` never blocks."""

    def __init__(self, conn: Connection) -> None:
        self._conn = conn
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._loop, name="worker-sender", daemon=True)
        self._thread.start()

    def put(self, message: tuple[Any, ...]) -> None:
        self._queue.put(message)

    def _loop(self) -> None:
        while True:
            message = self._queue.get()
            if message is None:
                return
            try:
                self._conn.send(message)
            except (OSError, ValueError):  # the parent is gone: nothing left to tell
                return

    def close(self, timeout_s: float = 10.0) -> None:
        self._queue.put(None)
        self._thread.join(timeout_s)


class _Publisher:
    """Writes the run's snapshots to the shared slots, at most every ``interval_s``.

    The run tells it of each cycle (``on_cycle``, cheap); it asks the run for the snapshot
    (``ServoRun.snapshot``, ``ServoRun.image_snapshot``) only when it writes one, so a
    snapshot is made at most once per write, not once per cycle. A cycle skipped by the
    rate limit is written later: at the next event (so a paused run shows where it
    paused) and at the end; an image skipped so is the one written next to the image slot.
    Every call comes from the run's thread (its hooks, and the flush after ``execute``).
    """

    def __init__(self, slots: SlotPair, job: int, interval_s: float) -> None:
        self._slots, self._job, self._interval_s = slots, job, interval_s
        self._last = self._last_image = -1e9
        self._run: ServoRun | None = None
        self._pending = self._pending_image = False

    def follow(self, run: ServoRun) -> None:
        """Publish the snapshots of ``run`` (before it executes)."""
        self._run = run

    def on_cycle(self, k: int, image: bool) -> None:
        now = time.perf_counter()
        self._pending = True
        if image:
            self._pending_image = True
        if now - self._last >= self._interval_s or (
            image and now - self._last_image >= self._interval_s
        ):
            self.flush(now)

    def flush(self, now: float | None = None) -> None:
        run = self._run
        if run is None:
            return
        now = time.perf_counter() if now is None else now
        latest = run.snapshot if self._pending else None
        image = run.image_snapshot if self._pending_image else None
        self._pending = self._pending_image = False
        data = pickle.dumps(latest, protocol=5) if latest is not None else None
        if data is not None:
            self._slots.latest.write(self._job, data)
            self._last = now
        if image is not None:
            self._slots.image.write(
                self._job, data if image is latest and data else pickle.dumps(image, protocol=5)
            )
            self._last_image = now


def prepare_job(
    job: RunJob,
    put: Callable[[tuple[Any, ...]], None],
    slots: SlotPair,
    resources: SimResources | None,
) -> tuple[ServoRun, _Publisher]:
    """The job's run, wired as a worker wires it, and its snapshot publisher.

    ``put`` takes the messages for the parent (``started``, ``samples``, ``event``,
    ``progress``), ``slots`` the snapshots; ``resources`` are the executing thread's.
    After ``run.execute()`` call ``publisher.flush()`` (the last cycle is published).
    """
    publisher = _Publisher(slots, job.job, job.snapshot_interval_s)
    tag = job.job
    progress_at = [0.0]

    def on_event(event: Event) -> None:
        publisher.flush()
        put(("event", tag, event))

    def on_progress(k: int, n: int) -> None:
        now = time.perf_counter()
        if now - progress_at[0] >= PROGRESS_EVERY_S or k >= n:
            progress_at[0] = now
            put(("progress", tag, k, n))

    hooks = RunHooks(
        on_start=lambda: put(("started", tag)),
        on_samples=lambda first_k, rows: put(("samples", tag, first_k, rows)),
        on_event=on_event,
        on_progress=on_progress,
        on_cycle=publisher.on_cycle,
    )
    run = build_run(
        job.config,
        hooks,
        image_every=job.image_every,
        flush_every_s=job.flush_every_s,
        resources=resources,
    )
    publisher.follow(run)
    return run, publisher


class _Worker:
    """The child side: builds runs from jobs, executes them, reports."""

    def __init__(
        self, cmd_conn: Connection, out: _Sender, slots: SlotPair, resources: SimResources
    ) -> None:
        self._cmd_conn = cmd_conn
        self._out = out
        self._slots = slots
        self._resources = resources
        self._jobs: queue.SimpleQueue[tuple[RunJob, ServoRun, _Publisher] | None]
        self._jobs = queue.SimpleQueue()
        self._runs: dict[int, ServoRun] = {}
        self._runs_lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, name="worker-commands", daemon=True)
        self._reader.start()

    # --- command reader thread ---------------------------------------------------------
    def _read(self) -> None:
        while True:
            try:
                message = self._cmd_conn.recv()
            except (EOFError, OSError):  # the parent died or closed the pipe
                break
            kind = message[0]
            if kind == "job":
                self._accept(message[1])
            elif kind == "command":
                with self._runs_lock:
                    run = self._runs.get(message[1])
                if run is not None:
                    run.submit(message[2])
            elif kind == "exit":
                break
        with self._runs_lock:
            for run in self._runs.values():
                run.stop()
        self._jobs.put(None)

    def _accept(self, job: RunJob) -> None:
        # the resources are the main thread's, which executes the run
        run, publisher = prepare_job(job, self._out.put, self._slots, self._resources)
        for command in job.commands:  # before the main thread can start it
            run.submit(command)
        with self._runs_lock:
            self._runs[job.job] = run
        self._jobs.put((job, run, publisher))

    # --- main thread ---------------------------------------------------------------
    def serve(self) -> None:
        while True:
            item = self._jobs.get()
            if item is None:
                return
            job, run, publisher = item
            try:
                result = run.execute()
            except Exception as exc:  # execute ends runs cleanly; this is a last resort
                result = RunResult(
                    RunStatus.FAILED,
                    f"internal error in the worker: {type(exc).__name__}: {exc}",
                    list(run.columns),
                    np.zeros((0, len(run.columns))),
                    [],
                    RunSummary(),
                )
            publisher.flush()
            if not job.return_rows:
                result = dataclasses.replace(result, rows=result.rows[:0])
            with self._runs_lock:
                self._runs.pop(job.job, None)
            self._out.put(("done", job.job, result))


def worker_main(
    cmd_conn: Connection, msg_conn: Connection, buffer: Any, lock: Any, capacity: int
) -> None:
    """Entry point of a worker process (``multiprocessing`` target).

    Args:
        cmd_conn: receives ``("job", RunJob)``, ``("command", job, Command)`` and
            ``("exit",)``.
        msg_conn: sends ``("ready", info)``, then per job ``("started", job)``,
            ``("samples", job, first_k, rows)``, ``("event", job, Event)``,
            ``("progress", job, k, n)`` and ``("done", job, RunResult)``.
        buffer, lock, capacity: the worker's :class:`SlotPair`.
    """
    # Ctrl-C in a terminal reaches the whole process group: the server stops the runs
    # itself (as 'stopped: the server shut down'), so the worker must not die of it.
    with contextlib.suppress(ValueError):
        signal.signal(signal.SIGINT, signal.SIG_IGN)
    out = _Sender(msg_conn)
    resources = SimResources()
    worker = _Worker(cmd_conn, out, SlotPair(buffer, lock, capacity), resources)
    t0 = time.perf_counter()
    try:  # compile the model and make the usual renderer now, before the first run
        resources.warm_up(CAMERA)
    except Exception as exc:  # no GL here? vision runs will fail at set-up with the reason
        log.warning("worker %d: warm-up failed: %s: %s", os.getpid(), type(exc).__name__, exc)
    out.put(("ready", {"pid": os.getpid(), "warm_up_s": time.perf_counter() - t0}))
    try:
        worker.serve()
    finally:
        out.close()
        resources.close()
