"""The run manager: a queue of runs, each executed in a worker process and stored as it goes.

Threads: the caller's threads (REST handlers, the viser view) call the public
methods, which hold one short lock while they decide (in memory only: no SQLite,
no files, no pipes); what they decided is then written to the store outside the
lock. Each running run executes in a worker process of a
:class:`server.workers.WorkerPool`, which alone owns that run's MuJoCo objects,
renderer and controller; commands go down to it, and the pool's reader thread of
that worker calls back here with the run's sample batches, events and end, which
that thread writes to the store. Snapshots are read from the worker's shared slot
when asked for (latest wins). A worker that dies fails its run with the reason.

A run counts as active (:meth:`RunManager.is_active`: it cannot be deleted, and
its store row may still change) from the moment ``submit`` reserves its place
until the store holds its end.
"""

from __future__ import annotations

import logging
import threading
import time
from collections import deque
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import Any, ClassVar, NoReturn

import numpy as np

from server.sim.config import RunConfig
from server.sim.live import validate_live_change
from server.sim.summary import RunSummary
from server.sim.types import Command, Event, RunResult, RunStatus, Snapshot
from server.store import RunNotFound, RunStore, new_run_id
from server.workers import RunHandle, RunHooks, WorkerPool, shared_pool
from server.workers.inline import InlinePool

__all__ = [
    "LimitExceeded",
    "ManagerClosed",
    "QueueFull",
    "RunAlreadyPaused",
    "RunManager",
    "RunNotFound",
    "RunNotPaused",
    "RunNotRunning",
    "RunStateError",
    "RunStillActive",
    "StatusCallback",
    "waiting_reason",
]

log = logging.getLogger(__name__)

StatusCallback = Callable[[str, RunStatus], None]
"""``callback(run_id, new_status)``, called on every status change (from any thread)."""

WARM_TIMEOUT_S = 60.0
"""How long :meth:`RunManager.start` waits for the first warm worker [s]."""

ENDING_WAIT_S = 30.0
"""How long :meth:`RunManager.delete` waits for a run whose end is being stored, or that
was asked to stop [s]."""

STOP_REASON = "stopped by request"
SHUTDOWN_REASON = "stopped: the server shut down"
QUEUED_STOP_REASON = "stopped before it started"
QUEUED_SHUTDOWN_REASON = "stopped: the server shut down before the run started"


def waiting_reason(live_run_id: str | None = None, fast_slots: int = 0) -> str:
    """What a queued run waits for, in words (GET /api/runs shows it as its ``reason``).

    ``live_run_id``: the realtime run a realtime run waits behind; else ``fast_slots``:
    how many fast runs hold every fast slot.
    """
    if live_run_id is not None:
        return f"waits for the live run {live_run_id[:8]} to end"
    if fast_slots:
        return f"waits for one of the {fast_slots} running fast runs to end"
    return "waits for a free slot"


class RunStateError(RuntimeError):
    """The run exists but is in the wrong state for the request (-> 409).

    Attributes:
        problem: what is wrong, as a stable name for clients (e.g. ``run_not_running``).
        status: the run's status when it is known.
    """

    problem: ClassVar[str] = "wrong_state"

    def __init__(self, message: str, status: RunStatus | None = None) -> None:
        super().__init__(message)
        self.status = status


class RunNotRunning(RunStateError):  # noqa: N818 - name fixed by docs/CONTRACTS.md
    """The run is not running (queued or ended), so it cannot be changed live."""

    problem = "run_not_running"


class RunAlreadyPaused(RunStateError):  # noqa: N818 - reads better at the call site
    """The run is paused already: pausing it again is refused (no second event)."""

    problem = "run_already_paused"


class RunNotPaused(RunStateError):  # noqa: N818 - reads better at the call site
    """The run is running, not paused, so it cannot be resumed."""

    problem = "run_not_paused"


class RunStillActive(RunStateError):  # noqa: N818 - reads better at the call site
    """The run is still queued or running (e.g. it cannot be deleted yet)."""

    problem = "run_still_active"


class QueueFull(RuntimeError):  # noqa: N818 - name fixed by docs/CONTRACTS.md
    """The queue holds ``max_queue`` waiting runs (-> 429)."""

    problem: ClassVar[str] = "queue_full"


class ManagerClosed(RuntimeError):  # noqa: N818 - reads better at the call site
    """The manager is not started or is shutting down (-> 503)."""

    problem: ClassVar[str] = "not_accepting_runs"


class LimitExceeded(ValueError):  # noqa: N818 - reads better at the call site
    """A config exceeds a server limit (-> 422); ``field`` names the config field."""

    def __init__(self, field_name: str, message: str) -> None:
        super().__init__(message)
        self.field = field_name


@dataclass(eq=False)
class _Pending:
    """A run waiting in the queue; ``stored`` once its row exists (only then may it start)."""

    run_id: str
    config: RunConfig
    stored: bool = False
    stop_requested: bool = False  #: stopped while its row was being created


@dataclass(eq=False)
class _Active:
    """A run given a slot; it executes in a worker process (``run`` is its handle)."""

    run_id: str
    config: RunConfig  #: the config with every accepted live change
    run: RunHandle = field(init=False)
    paused: bool = False  #: as requested (the run applies it at its next cycle)
    stop_reason: str | None = None  #: reason to store if the run ends 'stopped'
    store_error: str | None = None  #: first storage failure; ends the run 'failed'
    ending: bool = False  #: its end is being stored (it retires right after)
    done: threading.Event = field(default_factory=threading.Event)

    @property
    def realtime(self) -> bool:
        return self.config.pace == "realtime"


class RunManager:
    """Queues runs, executes each in a worker process, stores samples, events and status.

    Scheduling: at most one ``realtime`` run at a time, plus up to
    ``max_parallel`` ``fast`` runs; the others wait in a FIFO queue of at most
    ``max_queue`` runs (a run that cannot start is skipped by runs of the other
    pace behind it). Live changes are validated at once and applied by the run
    at its next cycle boundary, where they are recorded as events.

    Args:
        store: the run store (thread-safe); the manager writes every status to it.
        max_parallel: concurrent ``fast`` runs [-].
        max_queue: runs waiting to start [-].
        max_duration_s: longest accepted ``duration_s`` [s].
        max_samples: most control cycles per run [-] (None: no limit).
        flush_every_s: wall-clock interval of sample writes [s].
        image_every: keep the hand image of every N-th cycle (0: never) [-].
        pool: the worker processes to run in (default: this process's shared warm pool,
            :func:`server.workers.shared_pool`, grown to ``max_parallel + 1`` workers at
            :meth:`start`; the manager never closes a pool it was given or borrowed).
    """

    def __init__(
        self,
        store: RunStore,
        *,
        max_parallel: int = 2,
        max_queue: int = 16,
        max_duration_s: float = 3600.0,
        max_samples: int | None = None,
        flush_every_s: float = 0.5,
        image_every: int = 3,
        pool: WorkerPool | InlinePool | None = None,
    ) -> None:
        if max_parallel < 1:
            raise ValueError(f"max_parallel must be >= 1, got {max_parallel}")
        if max_queue < 0:
            raise ValueError(f"max_queue must be >= 0, got {max_queue}")
        if not max_duration_s > 0:
            raise ValueError(f"max_duration_s must be > 0, got {max_duration_s}")
        self._store = store
        self.max_parallel = max_parallel
        self.max_queue = max_queue
        self.max_duration_s = float(max_duration_s)
        self.max_samples = max_samples
        self._flush_every_s = flush_every_s
        self._image_every = image_every
        self._pool = pool
        self._lock = threading.Lock()  # state only: never held during store or file I/O
        self._submit_lock = threading.Lock()  # one submission at a time (not the state lock)
        self._ending: set[str] = set()  # taken off the queue, end being stored
        self._starting = False
        self._unstored_lock = threading.Lock()
        self._unstored: dict[str, tuple[RunStatus, str, dict[str, Any] | None]] = {}
        self._queue: deque[_Pending] = deque()
        self._active: dict[str, _Active] = {}  # in start order
        self._subscribers: list[StatusCallback] = []
        self._outbox: deque[tuple[str, RunStatus]] = deque()  # status changes not yet delivered
        self._deliver_lock = threading.Lock()
        self._started = False
        self._closing = False

    @property
    def store(self) -> RunStore:
        """The run store the manager writes to (for reading runs, samples and events)."""
        return self._store

    # --- life cycle -----------------------------------------------------------
    def start(self) -> None:
        """Mark runs left queued/running by a crash ``interrupted``; accept runs from now on.

        Also starts the warm worker processes and waits (up to ``WARM_TIMEOUT_S``) until
        one is ready, so that the first run starts in milliseconds.
        """
        with self._lock:
            if self._closing:
                raise ManagerClosed("the run manager has been shut down")
            if self._started or self._starting:
                return
            self._starting = True
        try:
            interrupted = self._store.mark_interrupted()  # before any run is accepted
            if self._pool is None:  # warm workers for one realtime run + max_parallel fast
                self._pool = shared_pool(self.max_parallel + 1)
            else:
                self._pool.ensure(self.max_parallel + 1)
            if not self._pool.wait_ready(WARM_TIMEOUT_S, count=1):  # the first run starts fast
                log.warning("no worker process was ready within %.0f s", WARM_TIMEOUT_S)
        finally:
            with self._lock:
                self._starting = False
        with self._lock:
            self._started = True
            for run_id in interrupted:
                log.warning("run %s was left active by a previous server: interrupted", run_id)
                self._emit_locked(run_id, RunStatus.INTERRUPTED)
        self._deliver()

    def shutdown(self, timeout_s: float = 10.0) -> None:
        """Stop queued runs at once and running runs at their next cycle; wait for their ends.

        Both end ``stopped`` with a reason saying the server shut down. A run still
        going after ``timeout_s`` [s] is left to its worker; the next start-up marks
        it ``interrupted``.
        """
        with self._lock:
            self._closing = True
            pending = [p for p in self._queue if p.stored]  # submit ends the others itself
            self._queue.clear()
            self._ending.update(p.run_id for p in pending)
            active = list(self._active.values())
            for entry in active:
                if entry.stop_reason is None:
                    entry.stop_reason = SHUTDOWN_REASON
                    entry.run.stop()
        for p in pending:
            self._end_queued(p.run_id, QUEUED_SHUTDOWN_REASON)
        self._deliver()
        deadline = time.monotonic() + timeout_s
        for entry in active:
            if not entry.done.wait(max(0.0, deadline - time.monotonic())):
                log.error("run %s did not stop within %.1f s", entry.run_id, timeout_s)

    # --- runs -------------------------------------------------------------------
    def submit(
        self,
        config: RunConfig,
        preset: str | None = None,
        *,
        study_id: str | None = None,
        study_point: Mapping[str, Any] | None = None,
    ) -> str:
        """Store a new run (status ``queued``) and start it when a slot is free.

        Submissions are taken one at a time (``create_run`` is a serialised store write
        anyway), so the queue never holds more than ``max_queue`` waiting runs. A study's
        run carries its ``study_id`` and its point in the study (stored with the run).

        Returns:
            The new run id (32 lowercase hex digits).

        Raises:
            LimitExceeded: the config exceeds ``max_duration_s`` or ``max_samples``.
            QueueFull: the run cannot start now and ``max_queue`` runs are waiting.
            ManagerClosed: the manager is not started or is shutting down.
        """
        self._check_limits(config)
        with self._submit_lock:
            pending = _Pending(new_run_id(), config)
            with self._lock:
                if not self._started or self._closing:
                    raise ManagerClosed("the run manager is not accepting runs (shutting down?)")
                if len(self._queue) >= self.max_queue and not self._slot_free(config):
                    raise QueueFull(
                        f"the queue is full ({self.max_queue} runs waiting); retry when a run ends"
                    )
                self._queue.append(pending)  # reserved: counted, active, not yet startable
            try:
                self._store.create_run(
                    config.model_dump(mode="json"),
                    preset,
                    run_id=pending.run_id,
                    study_id=study_id,
                    study_point=study_point,
                )
            except BaseException:
                with self._lock:
                    if pending in self._queue:
                        self._queue.remove(pending)
                raise
            with self._lock:
                queued = pending in self._queue  # else shut down meanwhile
                if queued and pending.stop_requested:
                    self._queue.remove(pending)
                    self._ending.add(pending.run_id)
                    self._emit_locked(pending.run_id, RunStatus.QUEUED)
                    queued = False
                if queued:
                    pending.stored = True
                    self._emit_locked(pending.run_id, RunStatus.QUEUED)
                    starts = self._dispatch_locked()
                elif self._closing:
                    self._ending.add(pending.run_id)
        if queued:
            self._launch(starts)
        elif pending.stop_requested:
            self._end_queued(pending.run_id, QUEUED_STOP_REASON)
        elif self._closing:
            self._end_queued(pending.run_id, QUEUED_SHUTDOWN_REASON)
            self._deliver()
            raise ManagerClosed("the run manager shut down before the run was queued")
        self._deliver()
        return pending.run_id

    def stop(self, run_id: str) -> None:
        """Stop a run: a queued one ends ``stopped`` at once, a running one at its next cycle.

        Stopping a run that is stopping already changes nothing (one ``stop`` event).

        Raises:
            RunNotFound: unknown id. RunNotRunning: the run has already ended.
        """
        with self._lock:
            entry = self._active.get(run_id)
            if entry is not None:
                if entry.stop_reason is None:  # one stop (and one 'stop' event) per run
                    entry.stop_reason = STOP_REASON
                    entry.run.stop()
                return
            if run_id in self._ending:
                return
            pending = self._find_pending(run_id)
            if pending is not None and not pending.stored:  # submit is storing it: it ends it
                pending.stop_requested = True
                return
            if pending is not None:
                self._queue.remove(pending)
                self._ending.add(run_id)
        if pending is None:
            self._raise_not_running(run_id)
        self._end_queued(run_id, QUEUED_STOP_REASON)
        self._deliver()

    def pause(self, run_id: str) -> None:
        """Pause a running run at its next cycle (recorded as a ``pause`` event).

        Raises:
            RunNotFound: unknown id. RunNotRunning: the run is not running.
            RunAlreadyPaused: it is paused (or asked to pause) already: no second event.
        """
        with self._lock:
            entry = self._active.get(run_id)
            if entry is not None:
                if entry.paused:
                    raise RunAlreadyPaused(f"run {run_id} is paused already", RunStatus.RUNNING)
                entry.paused = True
                entry.run.submit(Command("pause"))
                return
        self._raise_not_running(run_id)

    def resume(self, run_id: str) -> None:
        """Resume a paused run at its next cycle (recorded as a ``resume`` event).

        Raises:
            RunNotFound: unknown id. RunNotRunning: the run is not running.
            RunNotPaused: the run is running, not paused.
        """
        with self._lock:
            entry = self._active.get(run_id)
            if entry is not None:
                if not entry.paused:
                    raise RunNotPaused(f"run {run_id} is not paused", RunStatus.RUNNING)
                entry.paused = False
                entry.run.submit(Command("resume"))
                return
        self._raise_not_running(run_id)

    def patch(self, run_id: str, changes: Mapping[str, Any]) -> RunConfig:
        """Validate a live change now; the run applies it at its next cycle as a ``set`` event.

        Args:
            run_id: a running run.
            changes: new values of some of ``LIVE_FIELDS`` (JSON-like values).

        Returns:
            The run's config with this and every earlier accepted change.

        Raises:
            RunNotFound: unknown id. RunNotRunning: the run is not running.
            ValueError: a field that cannot change live, or an invalid value
                (pydantic.ValidationError names the field).
        """
        payload = dict(changes)
        with self._lock:
            entry = self._active.get(run_id)
            if entry is not None:  # validated under the lock: changes apply in order
                new = validate_live_change(entry.config, payload)
                entry.config = new
                entry.run.submit(Command("set", payload))
                return new
        self._raise_not_running(run_id)

    def delete(self, run_id: str) -> None:
        """Delete an ended run with its samples and events.

        A run whose end is being stored, or that was asked to stop and ends at its next
        cycle, is waited for (up to ``ENDING_WAIT_S``): a client that has read its end in
        the store, or has just stopped it, may delete it at once.

        Raises:
            RunNotFound: unknown id. RunStillActive: the run is queued or running.
        """
        with self._lock:
            entry = self._active.get(run_id)
            stopping = entry is not None and entry.stop_reason is not None
            ending = (entry is not None and entry.ending) or run_id in self._ending
        if ending or stopping:  # its end is near or being stored: wait for it to retire
            self.wait(run_id, ENDING_WAIT_S)
        with self._lock:
            if self._is_active_locked(run_id):
                if stopping:
                    raise RunStillActive(
                        f"run {run_id} was asked to stop but has not ended within "
                        f"{ENDING_WAIT_S:g} s: try the delete again later"
                    )
                raise RunStillActive(f"run {run_id} is still active: stop it first")
        # An ended run never becomes active again, so the (possibly long) cascade delete
        # runs outside the lock: the live run and every other request keep going.
        if not self._store.delete_run(run_id):
            raise RunNotFound(f"unknown run id {run_id!r}")

    # --- queries ----------------------------------------------------------------
    def live_run_id(self) -> str | None:
        """The running realtime run, else the newest running run, else None."""
        with self._lock:
            entries = list(self._active.values())
        for entry in reversed(entries):
            if entry.realtime:
                return entry.run_id
        return entries[-1].run_id if entries else None

    def snapshot(self, run_id: str | None = None) -> Snapshot | None:
        """The latest snapshot of a running run (default: the live run), else None.

        Read from the run's worker when asked (latest wins; the same object until a
        newer one arrives); nothing queues for a reader that asks rarely.
        """
        entry = self._entry(run_id)
        return entry.run.snapshot() if entry is not None else None

    def image_snapshot(self, run_id: str | None = None) -> Snapshot | None:
        """The latest snapshot that carries a hand image (default: the live run), else None."""
        entry = self._entry(run_id)
        return entry.run.image_snapshot() if entry is not None else None

    def current_config(self, run_id: str) -> RunConfig | None:
        """A running run's config with every accepted live change, else None."""
        entry = self._entry(run_id)
        return entry.config if entry is not None else None

    def is_paused(self, run_id: str) -> bool:
        """True while a running run is paused (or asked to pause at its next cycle)."""
        entry = self._entry(run_id)
        return entry is not None and entry.paused

    def is_active(self, run_id: str) -> bool:
        """True while the run is queued or running (until the store holds its end)."""
        with self._lock:
            return self._is_active_locked(run_id)

    def queued_reason(self, run_id: str) -> str | None:
        """What a queued run waits for (`waiting_reason`), or None when it is not queued."""
        with self._lock:
            pending = self._find_pending(run_id)
            if pending is None:
                return None
            if pending.config.pace == "realtime":
                live = next((e.run_id for e in self._active.values() if e.realtime), None)
                return waiting_reason(live_run_id=live)
            fast = sum(not e.realtime for e in self._active.values())
            return waiting_reason(fast_slots=fast if fast >= self.max_parallel else 0)

    def counts(self) -> dict[str, int]:
        """``{"queued": n, "running": n, "running_realtime": n}`` right now."""
        with self._lock:
            realtime = sum(e.realtime for e in self._active.values())
            return {
                "queued": len(self._queue),
                "running": len(self._active),
                "running_realtime": realtime,
            }

    def wait(self, run_id: str, timeout_s: float | None = None) -> bool:
        """Block until the run is no longer active (True) or ``timeout_s`` [s] passes (False)."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            with self._lock:
                entry = self._active.get(run_id)
                waiting = entry is None and self._is_active_locked(run_id)
            if entry is None and not waiting:
                return True
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            if entry is not None:
                entry.done.wait(left)
            else:
                time.sleep(0.01 if left is None else min(0.01, left))

    def subscribe(self, callback: StatusCallback) -> None:
        """Call ``callback(run_id, new_status)`` on every status change (any thread; be quick)."""
        with self._lock:
            self._subscribers.append(callback)

    # --- internals --------------------------------------------------------------
    def _check_limits(self, config: RunConfig) -> None:
        if config.duration_s > self.max_duration_s:
            raise LimitExceeded(
                "duration_s",
                f"duration_s: {config.duration_s:g} s is longer than this server's limit "
                f"of {self.max_duration_s:g} s",
            )
        if self.max_samples is not None and config.n_cycles > self.max_samples:
            raise LimitExceeded(
                "duration_s",
                f"duration_s: {config.n_cycles} control cycles (duration_s / control_period_s)"
                f" exceed this server's limit of {self.max_samples} samples per run",
            )

    def _is_active_locked(self, run_id: str) -> bool:
        return (
            run_id in self._active
            or run_id in self._ending
            or self._find_pending(run_id) is not None
        )

    def _slot_free(self, config: RunConfig) -> bool:
        """Whether a run of this pace could start now (lock held)."""
        realtime = sum(e.realtime for e in self._active.values())
        if config.pace == "realtime":
            return realtime == 0
        return len(self._active) - realtime < self.max_parallel

    def _dispatch_locked(self) -> list[_Active]:
        """Give the stored queued runs that fit a slot (lock held); :meth:`_launch` starts them."""
        starts: list[_Active] = []
        if self._closing:
            return starts
        for pending in list(self._queue):
            if not pending.stored or not self._slot_free(pending.config):
                continue
            self._queue.remove(pending)
            entry = _Active(pending.run_id, pending.config)
            entry.run = self._handle(entry)
            self._active[entry.run_id] = entry
            starts.append(entry)
        return starts

    def _handle(self, entry: _Active) -> RunHandle:
        """The run's handle (no I/O: it starts in :meth:`_launch`; commands wait in it)."""
        assert self._pool is not None
        hooks = RunHooks(
            on_samples=lambda first_k, rows: self._on_samples(entry, first_k, rows),
            on_event=lambda event: self._on_event(entry, event),
            on_done=lambda result: self._run_ended(entry, result),
        )
        return self._pool.prepare(
            entry.run_id,
            entry.config,
            hooks=hooks,
            image_every=self._image_every,
            flush_every_s=self._flush_every_s,
            return_rows=False,  # the rows are in the store already, batch by batch
        )

    def _launch(self, starts: list[_Active]) -> None:
        """Mark the runs given a slot running in the store and hand them to workers (no lock)."""
        while starts:
            entry = starts.pop(0)
            try:
                self._store.set_columns(entry.run_id, entry.run.columns)
                self._store.mark_running(entry.run_id)
                with self._lock:
                    closing = self._closing
                    if not closing:  # before the thread exists: its end is emitted after this
                        self._emit_locked(entry.run_id, RunStatus.RUNNING)
                if closing:
                    self._finish_quietly(entry.run_id, RunStatus.STOPPED, SHUTDOWN_REASON)
                    starts += self._retire(entry, RunStatus.STOPPED)
                    continue
                assert self._pool is not None
                self._pool.start(entry.run)  # its end comes back through _run_ended
            except Exception as exc:  # a store or pool failure: this run fails, others go on
                log.exception("could not start run %s", entry.run_id)
                reason = f"could not start: {type(exc).__name__}: {exc}"
                self._finish_quietly(entry.run_id, RunStatus.FAILED, reason)
                starts += self._retire(entry, RunStatus.FAILED)

    def _retire(self, entry: _Active, status: RunStatus) -> list[_Active]:
        """Forget an ended run whose end is stored; return the runs that can start now."""
        with self._lock:
            self._active.pop(entry.run_id, None)
            self._emit_locked(entry.run_id, status)
            starts = self._dispatch_locked()
        entry.done.set()
        return starts

    def _end_queued(self, run_id: str, reason: str) -> None:
        """Store the end of a run taken off the queue (in ``_ending``), then forget it."""
        self._finish_quietly(run_id, RunStatus.STOPPED, reason)
        with self._lock:
            self._ending.discard(run_id)
            self._emit_locked(run_id, RunStatus.STOPPED)

    def _run_ended(self, entry: _Active, result: RunResult) -> None:
        """A run's end, from its worker's reader thread: store it, start what waits.

        A worker that died ends its run ``failed`` with the reason (``worker process
        died: signal 9 (SIGKILL)``) and no summary.
        """
        status, reason = result.status, result.reason
        summary: RunSummary | None = result.summary
        if entry.run.died:
            summary = None  # the worker's rows since its last batch are lost with it
        if entry.store_error is not None:
            status, reason = RunStatus.FAILED, f"storing the run failed: {entry.store_error}"
        elif status is RunStatus.STOPPED and entry.stop_reason is not None:
            reason = entry.stop_reason
        starts: list[_Active] = []
        with self._lock:
            entry.ending = True
        try:
            self._finish_quietly(entry.run_id, status, reason, summary)
        finally:
            starts = self._retire(entry, status)
            self._launch(starts)  # may write to the store from this thread
            self._deliver()  # subscribers may read the store from this thread too
            self._release_connection()  # this reader thread serves the worker's next run

    def _on_samples(self, entry: _Active, first_k: int, rows: np.ndarray) -> None:
        if entry.store_error is not None:
            return
        try:
            self._store.append_samples(entry.run_id, first_k, rows)
        except Exception as exc:
            self._storage_failed(entry, exc)

    def _on_event(self, entry: _Active, event: Event) -> None:
        if entry.store_error is not None:
            return
        try:
            self._store.append_event(entry.run_id, event.t_s, event.kind, event.payload)
        except Exception as exc:
            self._storage_failed(entry, exc)

    @staticmethod
    def _storage_failed(entry: _Active, exc: Exception) -> None:
        log.error("run %s: storing failed, stopping it: %s", entry.run_id, exc)
        entry.store_error = f"{type(exc).__name__}: {exc}"
        entry.run.stop()

    def _finish_quietly(
        self,
        run_id: str,
        status: RunStatus,
        reason: str | None,
        summary: RunSummary | None = None,
    ) -> None:
        """Store a run's end (never under the lock); keep it in memory if the write fails."""
        stored = summary.model_dump(mode="json") if summary is not None else None
        try:
            self._store.finish_run(run_id, status, reason, stored)
        except Exception as exc:
            log.exception("could not store the end of run %s (%s)", run_id, status)
            note = f"{reason or status} (this end could not be stored: {exc})"
            with self._unstored_lock:
                self._unstored[run_id] = (status, note, stored)

    def ended_unstored(self, run_id: str) -> tuple[RunStatus, str] | None:
        """(status, reason) of a run whose end could not be written (e.g. a full disk).

        Tries the write again first; once it succeeds the store is the truth again.
        """
        with self._unstored_lock:
            pending = self._unstored.get(run_id)
        if pending is None:
            return None
        status, note, summary = pending
        try:
            self._store.finish_run(run_id, status, note, summary)
        except ValueError:  # the store already holds an end (e.g. marked interrupted)
            pass
        except Exception:
            return status, note
        with self._unstored_lock:
            self._unstored.pop(run_id, None)
        return None

    def _release_connection(self) -> None:
        try:
            self._store.release_connection()
        except Exception:
            log.exception("could not close a run thread's store connection")

    def _entry(self, run_id: str | None) -> _Active | None:
        rid = run_id if run_id is not None else self.live_run_id()
        if rid is None:
            return None
        with self._lock:
            return self._active.get(rid)

    def _find_pending(self, run_id: str) -> _Pending | None:
        for p in self._queue:
            if p.run_id == run_id:
                return p
        return None

    def _raise_not_running(self, run_id: str) -> NoReturn:
        """Raise RunNotFound or RunNotRunning for a run that is not running (no lock held)."""
        record = self._store.get_run(run_id)
        if record is None:
            raise RunNotFound(f"unknown run id {run_id!r}")
        raise RunNotRunning(f"run {run_id} is {record.status.value}, not running", record.status)

    def _emit_locked(self, run_id: str, status: RunStatus) -> None:
        """Queue a status change for the subscribers, in the order it happened (lock held)."""
        if self._subscribers:
            self._outbox.append((run_id, status))

    def _deliver(self) -> None:
        """Call the subscribers with queued status changes, in order, outside the lock.

        One thread delivers at a time; a thread that finds another delivering
        leaves its changes to it (so a callback may call the manager).
        """
        while True:
            if not self._deliver_lock.acquire(blocking=False):
                return
            try:
                while True:
                    with self._lock:
                        if not self._outbox:
                            break
                        run_id, status = self._outbox.popleft()
                        callbacks = list(self._subscribers)
                    for callback in callbacks:
                        try:
                            callback(run_id, status)
                        except Exception:
                            log.exception("status subscriber %r failed", callback)
            finally:
                self._deliver_lock.release()
            with self._lock:
                if not self._outbox:
                    return
