"""A warm pool of worker processes; each run executes in one of them.

Parent side of :mod:`server.workers.process`. The pool starts ``size`` workers at once
(each loads the interpreter, MuJoCo and the simulation stack before the first run),
gives each submitted run to an idle worker (FIFO when all are busy), and starts a new
worker when one dies. Per worker the server process holds two pipes, one shared
snapshot buffer and one *reader thread* that waits (without the GIL) for the worker's
messages and calls the run's :class:`RunHooks`.

Start method: ``forkserver`` on Linux (a single-threaded server process that has
imported the simulation stack forks each worker, so a worker is ready in a fraction of
a second), else ``spawn``; ``PA10_SERVO_WORKER_START`` overrides it. Never ``fork``: the
server process has threads (uvicorn, viser, the readers).
"""

from __future__ import annotations

import contextlib
import dataclasses
import itertools
import logging
import multiprocessing as mp
import multiprocessing.connection as mp_connection
import os
import pickle
import signal
import sys
import threading
import time
from collections import deque
from collections.abc import Mapping
from multiprocessing.context import BaseContext
from typing import Any, TypedDict, Unpack

import numpy as np

from server.sim.columns import sample_columns
from server.sim.config import RunConfig
from server.sim.summary import RunSummary
from server.sim.types import Command, Event, RunResult, RunStatus, Snapshot
from server.workers.execute import NO_HOOKS, RunHooks
from server.workers.process import RunJob, _Sender, worker_main
from server.workers.slot import SlotPair

__all__ = [
    "DEFAULT_SLOT_CAPACITY",
    "START_METHOD_ENV",
    "PoolBase",
    "RunHandle",
    "RunOptions",
    "WorkerPool",
    "default_start_method",
    "exit_reason",
    "shared_pool",
]

log = logging.getLogger(__name__)

START_METHOD_ENV = "PA10_SERVO_WORKER_START"
"""Environment variable that overrides the start method (``forkserver`` or ``spawn``)."""

DEFAULT_SLOT_CAPACITY = 1_400_000
"""Bytes per snapshot slot: a pickled snapshot with a 640×480 RGB image (≈ 0.93 MB) fits."""

MAX_EARLY_DEATHS = 3
"""Workers in a row that may end before they are ready before the pool gives up."""

_PRELOAD = ["server.workers.process"]
"""Modules the forkserver imports once, so that forked workers start with them loaded."""


def default_start_method() -> str:
    """``PA10_SERVO_WORKER_START`` if set, else ``forkserver`` on Linux, else ``spawn``."""
    chosen = os.environ.get(START_METHOD_ENV, "").strip()
    if chosen:
        if chosen not in ("forkserver", "spawn"):
            raise ValueError(f"{START_METHOD_ENV}: expected forkserver or spawn, got {chosen!r}")
        return chosen
    if sys.platform.startswith("linux") and "forkserver" in mp.get_all_start_methods():
        return "forkserver"
    return "spawn"


def exit_reason(exitcode: int | None) -> str:
    """Why a worker's run failed, from the worker's exit code (negative: a signal)."""
    if exitcode is None:
        return "worker process stopped responding"
    if exitcode < 0:
        try:
            name = f" ({signal.Signals(-exitcode).name})"
        except ValueError:
            name = ""
        return f"worker process died: signal {-exitcode}{name}"
    return f"worker process died: exit code {exitcode}"


class RunHandle:
    """A run submitted to a :class:`WorkerPool`: commands go down, state comes back.

    Thread-safe. Commands sent before the run reaches a worker are kept and sent with it
    (in its inbox before its first cycle, so none is lost, however short the run); each
    is applied at the next cycle boundary and recorded as an event (``set``, ``pause``,
    ``resume``, ``stop``).
    """

    def __init__(self, job: int, run_id: str, config: RunConfig, hooks: RunHooks) -> None:
        self.job = job
        self.run_id = run_id
        self.config = config
        self.hooks = hooks
        self.columns = sample_columns(config)
        self._lock = threading.Lock()
        self._worker: _Proc | None = None
        self._launched = False
        self._pending: list[Command] = []
        self._job_message: RunJob | None = None
        self._events: list[Event] = []
        self._snap_lock = threading.Lock()
        self._snaps: dict[str, tuple[int, Snapshot | None]] = {
            "latest": (0, None),
            "image": (0, None),
        }
        self._done = threading.Event()
        self._started = threading.Event()
        self._result: RunResult | None = None
        self.paused = False
        self.died = False  #: True if its worker process died (the result says why)
        self.progress: tuple[int, int] = (0, config.n_cycles)

    # --- commands ------------------------------------------------------------------------
    def submit(self, command: Command) -> None:
        """Send a command to the run (applied at its next cycle); ignored once it has ended."""
        with self._lock:  # never blocks: the worker's sender thread writes the pipe
            if self._done.is_set():
                return
            if not self._launched:
                self._pending.append(command)
            elif self._worker is not None:
                self._worker.send(("command", self.job, command))

    def stop(self) -> None:
        """End the run as ``stopped`` at its next cycle."""
        self.submit(Command("stop"))

    def pause(self) -> None:
        """Pause the run at its next cycle."""
        self.submit(Command("pause"))

    def resume(self) -> None:
        """Resume a paused run at its next cycle."""
        self.submit(Command("resume"))

    def set(self, changes: Mapping[str, Any]) -> None:
        """Change live fields (``server.sim.live.LIVE_FIELDS``); the run validates and applies
        them at its next cycle (a ``set`` event, or ``rejected`` with the error)."""
        self.submit(Command("set", dict(changes)))

    # --- state ---------------------------------------------------------------------------
    @property
    def pid(self) -> int | None:
        """Process id of the worker running it (None before it starts)."""
        worker = self._worker
        return worker.process.pid if worker is not None else None

    @property
    def started(self) -> bool:
        """True once the run's first cycle has run."""
        return self._started.is_set()

    def wait_started(self, timeout_s: float | None = None) -> bool:
        """Block until the first cycle ran or the run ended (True), or ``timeout_s`` passes."""
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while not self._started.is_set() and not self._done.is_set():
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return False
            self._started.wait(0.05 if left is None else min(0.05, left))
        return True

    def done(self) -> bool:
        """True once the run has ended (its result is there)."""
        return self._done.is_set()

    def wait(self, timeout_s: float | None = None) -> bool:
        """Block until the run has ended (True) or ``timeout_s`` [s] passes (False)."""
        return self._done.wait(timeout_s)

    def result(self, timeout_s: float | None = None) -> RunResult:
        """The final result (waits for it).

        Raises:
            TimeoutError: the run has not ended within ``timeout_s`` [s].
        """
        if not self._done.wait(timeout_s):
            raise TimeoutError(f"run {self.run_id} has not ended within {timeout_s} s")
        assert self._result is not None
        return self._result

    def snapshot(self) -> Snapshot | None:
        """The run's latest snapshot (None before its first cycle); the same object until
        a newer one arrives. Nothing queues: a reader that looks rarely skips snapshots."""
        return self._read("latest")

    def image_snapshot(self) -> Snapshot | None:
        """The latest snapshot that carries a hand image, else None."""
        return self._read("image")

    def _read(self, which: str) -> Snapshot | None:
        worker = self._worker
        with self._snap_lock:
            seq, snap = self._snaps[which]
            if worker is None:
                return snap
            slot = worker.slots.latest if which == "latest" else worker.slots.image
            got = slot.read(self.job, newer_than=seq)
            if got is not None:
                snap = pickle.loads(got[1])  # from our own worker process
                self._snaps[which] = (got[0], snap)
            return snap

    # --- called by the pool (reader threads) -----------------------------------------------
    def _launch(self, worker: _Proc) -> None:
        assert self._job_message is not None
        with self._lock:
            self._worker = worker
            # the commands sent before: with the job, in the run's inbox before it starts
            job = dataclasses.replace(self._job_message, commands=tuple(self._pending))
            worker.send(("job", job))
            self._pending.clear()
            self._launched = True

    def _on_message(self, kind: str, args: tuple[Any, ...]) -> None:
        hooks = self.hooks
        if kind == "samples":
            _call(hooks.on_samples, *args)
        elif kind == "event":
            event: Event = args[0]
            self._events.append(event)
            if event.kind in ("pause", "resume"):
                self.paused = event.kind == "pause"
            _call(hooks.on_event, event)
        elif kind == "progress":
            self.progress = (int(args[0]), int(args[1]))
            _call(hooks.on_progress, *args)
        elif kind == "started":
            self._started.set()
            _call(hooks.on_start)

    def _finish(self, result: RunResult) -> None:
        with self._lock:
            if self._done.is_set():
                return
            self._result = result
            self.paused = False
        _call(self.hooks.on_done, result)
        self._done.set()

    def _fail(self, reason: str, *, died: bool = False) -> None:
        self.died = died
        width = len(self.columns)
        self._finish(
            RunResult(
                RunStatus.FAILED,
                reason,
                list(self.columns),
                np.zeros((0, width)),
                self._events,
                RunSummary(),
            )
        )


def _call(callback: Any, *args: Any) -> None:
    if callback is None:
        return
    try:
        callback(*args)
    except Exception:  # a hook must never take the reader thread down
        log.exception("run hook %r failed", callback)


class _Proc:
    """The server-process side of one worker: its process, pipes, slots and reader thread."""

    def __init__(self, pool: WorkerPool, ctx: BaseContext, capacity: int, index: int) -> None:
        self.pool = pool
        self.index = index
        self.slots = SlotPair.create(ctx, capacity)
        self._cmd_child, self._cmd = ctx.Pipe(duplex=False)
        self._msg, self._msg_child = ctx.Pipe(duplex=False)
        self.process = ctx.Process(  # type: ignore[attr-defined]
            target=worker_main,
            args=(self._cmd_child, self._msg_child, self.slots.buffer, self.slots.lock, capacity),
            name=f"pa10-worker-{index}",
            daemon=True,
        )
        self.ready = False
        self.handle: RunHandle | None = None  # guarded by the pool's lock
        self.retiring = False
        self._out = _Sender(self._cmd)  # what we send waits here, never in the caller
        self.started = threading.Event()  # set once the process is started (or failed to)
        # The reader thread starts the process (a forkserver start can take a second):
        # nobody else waits for it, and messages sent meanwhile wait in the pipe.
        self.thread = threading.Thread(
            target=self._run, name=f"pa10-worker-{index}-reader", daemon=True
        )
        self.thread.start()

    def send(self, message: tuple[Any, ...]) -> None:
        """Queue a message for the worker (never blocks; lost if the worker is gone)."""
        self._out.put(message)

    def _run(self) -> None:
        try:
            self.process.start()
        except Exception as exc:
            log.error("could not start a worker process: %s: %s", type(exc).__name__, exc)
            self.started.set()
            self._out.close(timeout_s=1.0)
            self.pool._on_exit(self)
            return
        self.started.set()
        self._cmd_child.close()  # so that our reads see end-of-file when the worker dies
        self._msg_child.close()
        self._read_loop()

    def _read_loop(self) -> None:
        conn, sentinel = self._msg, self.process.sentinel
        while True:
            try:
                ready = mp_connection.wait([conn, sentinel])
            except OSError:
                break
            if conn in ready:
                try:
                    message = conn.recv()
                except (EOFError, OSError):
                    break
                self.pool._on_message(self, message)
                continue
            self._drain()
            break
        self.process.join(5.0)
        self._out.close(timeout_s=1.0)
        with contextlib.suppress(OSError):
            conn.close()
        with contextlib.suppress(OSError):
            self._cmd.close()
        self.pool._on_exit(self)

    def _drain(self) -> None:
        """Deliver what the worker sent before it ended."""
        while True:
            try:
                if not self._msg.poll(0):
                    return
                message = self._msg.recv()
            except (EOFError, OSError):
                return
            self.pool._on_message(self, message)


class RunOptions(TypedDict, total=False):
    """The options of a run handed to a pool (see :meth:`WorkerPool.prepare`)."""

    hooks: RunHooks
    image_every: int
    flush_every_s: float
    return_rows: bool


class PoolBase:
    """What both pools (:class:`WorkerPool`, ``InlinePool``) share: :meth:`submit`."""

    def prepare(self, run_id: str, config: RunConfig, **options: Unpack[RunOptions]) -> RunHandle:
        """A handle for a run that :meth:`start` will start."""
        raise NotImplementedError

    def start(self, handle: RunHandle) -> None:
        """Start a prepared run (or queue it until it can start)."""
        raise NotImplementedError

    def submit(self, run_id: str, config: RunConfig, **options: Unpack[RunOptions]) -> RunHandle:
        """:meth:`prepare` with the same options, then :meth:`start`: the run starts now
        if it can, else when it can (FIFO).

        Raises:
            RuntimeError: the pool is closed.
        """
        handle = self.prepare(run_id, config, **options)
        self.start(handle)
        return handle


class WorkerPool(PoolBase):
    """A pool of warm worker processes; each submitted run executes in one of them.

    Args:
        size: workers started at once and kept (a dead one is replaced) [-].
        max_workers: most workers at once (default ``size``); beyond, runs wait (FIFO).
        start_method: ``forkserver`` or ``spawn`` (default: :func:`default_start_method`).
        slot_capacity: bytes per snapshot slot (see :data:`DEFAULT_SLOT_CAPACITY`).
        snapshot_interval_s: least wall time between two snapshots a worker publishes [s].

    Example (a study)::

        with WorkerPool(2) as pool:
            handles = [pool.submit(f"run-{i}", cfg) for i, cfg in enumerate(configs)]
            results = [h.result() for h in handles]      # RunResult, all rows included
    """

    def __init__(
        self,
        size: int = 1,
        *,
        max_workers: int | None = None,
        start_method: str | None = None,
        slot_capacity: int = DEFAULT_SLOT_CAPACITY,
        snapshot_interval_s: float = 0.01,
    ) -> None:
        if size < 0:
            raise ValueError(f"size: must be >= 0, got {size}")
        method = start_method or default_start_method()
        ctx = mp.get_context(method)
        if method == "forkserver":
            ctx.set_forkserver_preload(_PRELOAD)
        self.start_method = method
        self._ctx = ctx
        self._capacity = slot_capacity
        self._snapshot_interval_s = snapshot_interval_s
        self._lock = threading.Lock()
        self._size = size
        self._max = max(size, max_workers or size, 1)
        self._workers: list[_Proc] = []
        self._queue: deque[RunHandle] = deque()
        self._jobs = itertools.count(1)
        self._names = itertools.count(1)
        self._closing = False
        self._early_deaths = 0  # workers in a row that ended before they were ready
        self._broken: str | None = None  # why no worker can start (then runs fail at once)
        with self._lock:
            for _ in range(size):
                self._spawn_locked()

    # --- public ----------------------------------------------------------------------------
    def prepare(
        self,
        run_id: str,
        config: RunConfig,
        *,
        hooks: RunHooks = NO_HOOKS,
        image_every: int = 0,
        flush_every_s: float = 0.5,
        return_rows: bool = True,
    ) -> RunHandle:
        """A handle for a run that :meth:`start` will start.

        Commands sent to it before (``stop``, ``set``...) are kept and sent with the run.
        Touches no lock of the pool and does no I/O.

        Args:
            run_id: the caller's name of the run (logs, :attr:`RunHandle.run_id`).
            config: the run configuration.
            hooks: callbacks, called in this process (see :class:`RunHooks`).
            image_every: attach the hand image to every N-th snapshot (0: never).
            flush_every_s: wall-clock interval of sample batches [s].
            return_rows: the result carries every row (else only the batches do).
        """
        job = next(self._jobs)
        handle = RunHandle(job, run_id, config, hooks)
        handle._job_message = RunJob(
            job,
            run_id,
            config,
            image_every=image_every,
            flush_every_s=flush_every_s,
            return_rows=return_rows,
            snapshot_interval_s=self._snapshot_interval_s,
        )
        return handle

    def start(self, handle: RunHandle) -> None:
        """Give a prepared run to an idle worker, or queue it until one is idle.

        Raises:
            RuntimeError: the pool is closed.
        """
        with self._lock:
            if self._closing:
                raise RuntimeError("the worker pool is closed")
            broken = self._broken
            if broken is None:
                self._queue.append(handle)
        if broken is not None:
            handle._fail(broken)
            return
        self._assign()

    def ensure(self, size: int) -> None:
        """Keep at least ``size`` warm workers from now on (start the missing ones)."""
        with self._lock:
            if self._closing:
                return
            self._size = max(self._size, size)
            self._max = max(self._max, size)
            while len(self._workers) < self._size:
                self._spawn_locked()

    @property
    def size(self) -> int:
        """Workers kept warm [-]."""
        return self._size

    def pids(self) -> list[int]:
        """Process ids of the live workers."""
        with self._lock:
            return [w.process.pid for w in self._workers if w.process.pid is not None]

    def idle(self) -> int:
        """Workers without a run right now [-]."""
        with self._lock:
            return sum(w.handle is None for w in self._workers)

    def wait_ready(self, timeout_s: float = 60.0, count: int | None = None) -> bool:
        """Block until ``count`` workers (default: all) are warm (True), the pool cannot
        start workers, or ``timeout_s`` [s] passes (False)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            with self._lock:
                want = self._size if count is None else min(count, self._size)
                if sum(w.ready for w in self._workers) >= want:
                    return True
                if self._broken is not None:
                    return False
            time.sleep(0.02)
        return False

    def close(self, timeout_s: float = 10.0) -> None:
        """Stop every run (``stopped``), end the workers, wait up to ``timeout_s`` [s]."""
        with self._lock:
            if self._closing and not self._workers:
                return
            self._closing = True
            queued = list(self._queue)
            self._queue.clear()
            workers = list(self._workers)
        for handle in queued:
            width = len(handle.columns)
            handle._finish(
                RunResult(
                    RunStatus.STOPPED,
                    "stopped: the worker pool closed before the run started",
                    list(handle.columns),
                    np.zeros((0, width)),
                    [],
                    RunSummary(),
                )
            )
        for w in workers:
            w.retiring = True
            w.send(("exit",))
        deadline = time.monotonic() + timeout_s
        for w in workers:
            if not w.started.wait(max(0.0, deadline - time.monotonic())) or w.process.pid is None:
                continue
            w.process.join(max(0.0, deadline - time.monotonic()))
            if w.process.is_alive():
                log.error("worker %s did not exit within %.1f s: killed", w.process.pid, timeout_s)
                w.process.kill()
                w.process.join(2.0)
        for w in workers:
            w.thread.join(max(0.1, deadline - time.monotonic()))

    def __enter__(self) -> WorkerPool:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    # --- internals -------------------------------------------------------------------------
    def _spawn_locked(self) -> _Proc:
        worker = _Proc(self, self._ctx, self._capacity, next(self._names))
        self._workers.append(worker)
        return worker

    def _assign(self) -> None:
        """Give waiting runs to idle workers (start workers up to ``max_workers``)."""
        launches: list[tuple[_Proc, RunHandle]] = []
        with self._lock:
            while self._queue and not self._closing:
                idle = [w for w in self._workers if w.handle is None and not w.retiring]
                if not idle and len(self._workers) < self._max:
                    idle = [self._spawn_locked()]
                if not idle:
                    break
                worker = max(idle, key=lambda w: w.ready)  # a warm one first
                handle = self._queue.popleft()
                worker.handle = handle
                launches.append((worker, handle))
        for worker, handle in launches:
            handle._launch(worker)

    def _on_message(self, worker: _Proc, message: tuple[Any, ...]) -> None:
        kind = message[0]
        if kind == "ready":
            with self._lock:
                worker.ready = True
                self._early_deaths = 0
            return
        with self._lock:
            handle = worker.handle
            if handle is None or handle.job != message[1]:
                return
            if kind == "done":
                worker.handle = None  # idle before on_done, which may submit the next run
        if kind == "done":
            handle._finish(message[2])
            self._assign()
        else:
            handle._on_message(kind, message[2:])

    def _on_exit(self, worker: _Proc) -> None:
        """A worker ended (or never started): fail its run, start a replacement."""
        stranded: list[RunHandle] = []
        with self._lock:
            if worker in self._workers:
                self._workers.remove(worker)
            handle, worker.handle = worker.handle, None
            if not worker.ready and not worker.retiring:
                self._early_deaths += 1
                if self._early_deaths >= MAX_EARLY_DEATHS and self._broken is None:
                    self._broken = (
                        f"no worker process could start ({self._early_deaths} in a row ended "
                        f"before they were ready; last: {exit_reason(worker.process.exitcode)})"
                    )
                    log.error("worker pool: %s", self._broken)
            if self._broken is not None and not any(w.ready for w in self._workers):
                stranded, self._queue = list(self._queue), deque()
            replace = not self._closing and self._broken is None and len(self._workers) < self._size
            if replace:
                self._spawn_locked()
        for waiting in stranded:
            waiting._fail(self._broken or "no worker process")
        if handle is not None:
            reason = exit_reason(worker.process.exitcode)
            log.error("run %s failed: %s", handle.run_id, reason)
            handle._fail(reason, died=True)
        elif not worker.retiring:
            log.warning("idle %s", exit_reason(worker.process.exitcode))
        self._assign()


_shared: WorkerPool | None = None
_shared_lock = threading.Lock()


def shared_pool(size: int = 1) -> WorkerPool:
    """This process's shared pool, started on first use and grown to at least ``size``.

    The run manager borrows it (one per process: a server has one manager; a test
    session reuses the same warm workers across managers). Closed at interpreter exit.
    """
    global _shared
    with _shared_lock:
        if _shared is None:
            import atexit

            _shared = WorkerPool(size)
            atexit.register(_shared.close)
        else:
            _shared.ensure(size)
        return _shared
