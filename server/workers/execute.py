"""One run function for every process: a worker, the CLI, a test, a Ray task.

:func:`execute_run` runs a configuration in the calling thread and reports through
:class:`RunHooks`; :func:`run_to_result` is the pure form (config in, result out) that a
process pool or a Ray task calls. Both give the same numbers for the same config (seed
included) wherever they run: a run owns its MuJoCo data, tracker and controller, and
nothing else feeds into it. A thread that runs one run after another keeps the compiled
model and the renderer (:class:`server.sim.resources.SimResources`, one per thread):
only its first run pays for them.
"""

from __future__ import annotations

import threading
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from server.sim.config import RunConfig
from server.sim.resources import SimResources
from server.sim.run import ServoRun
from server.sim.types import Event, RunResult, Snapshot

__all__ = ["RunHooks", "build_run", "execute_run", "run_to_result", "thread_resources"]


@dataclass(frozen=True)
class RunHooks:
    """Callbacks of a run; each is optional and must be quick.

    In-process (:func:`execute_run`) they are called in the run's thread. For a run in
    a worker (:class:`server.workers.WorkerPool`) they are called in the server process,
    in the reader thread of that worker, in the order the worker sent them; snapshots
    are not pushed there: read them with :meth:`RunHandle.snapshot` (latest wins).

    Attributes:
        on_start: the first cycle has run (set-up is done).
        on_samples: ``(first_k, rows (N, C))``: the rows of cycles first_k … first_k+N-1,
            every ``flush_every_s`` of wall time and at the end.
        on_event: each applied command, recorded at the cycle it acts on.
        on_snapshot: each cycle's snapshot (in-process only; the run makes one every cycle
            for it).
        on_cycle: ``(k, image)`` after every cycle: its index and whether it has the hand
            image (in-process only). Cheaper than ``on_snapshot`` for a hook that wants only
            some snapshots: it reads them from the run (``ServoRun.snapshot``,
            ``ServoRun.image_snapshot``) when it wants one.
        on_progress: ``(k, n_cycles)``: after every cycle in-process; a few times a
            second (and at the end) from a worker.
        on_done: the final result (from a worker only; in-process it is the return value).
    """

    on_start: Callable[[], None] | None = None
    on_samples: Callable[[int, np.ndarray], None] | None = None
    on_event: Callable[[Event], None] | None = None
    on_snapshot: Callable[[Snapshot], None] | None = None
    on_progress: Callable[[int, int], None] | None = None
    on_cycle: Callable[[int, bool], None] | None = None
    on_done: Callable[[RunResult], None] | None = None


NO_HOOKS = RunHooks()

_local = threading.local()


def thread_resources() -> SimResources:
    """The calling thread's kept model and renderers (made on first use, kept until exit)."""
    res: SimResources | None = getattr(_local, "resources", None)
    if res is None:
        res = _local.resources = SimResources()
    return res


def build_run(
    config: RunConfig,
    hooks: RunHooks = NO_HOOKS,
    *,
    image_every: int = 0,
    flush_every_s: float = 0.5,
    resources: SimResources | None = None,
) -> ServoRun:
    """A :class:`ServoRun` wired to ``hooks``; call ``execute()`` on it in the owning thread.

    Use this instead of :func:`execute_run` when another thread must send the run
    commands (``run.submit``) while it executes. ``resources``: the model and renderers
    to reuse; they belong to the thread that will call ``execute`` (None: fresh ones).
    """
    on_start, on_cycle = hooks.on_start, hooks.on_cycle
    cycled = on_cycle if on_start is None else _starting(on_start, on_cycle)
    # the run makes a snapshot every cycle only for on_snapshot; else only those read
    # (ServoRun.snapshot, ServoRun.image_snapshot)
    return ServoRun(
        config,
        on_samples=hooks.on_samples,
        on_event=hooks.on_event,
        on_snapshot=hooks.on_snapshot,
        on_cycle=cycled,
        image_every=image_every,
        flush_every_s=flush_every_s,
        progress=hooks.on_progress,
        resources=resources,
    )


def _starting(
    on_start: Callable[[], None], on_cycle: Callable[[int, bool], None] | None
) -> Callable[[int, bool], None]:
    """An ``on_cycle`` hook that calls ``on_start`` after the first cycle, then ``on_cycle``."""
    started = [False]

    def cycled(k: int, image: bool) -> None:
        if not started[0]:
            started[0] = True
            on_start()
        if on_cycle is not None:
            on_cycle(k, image)

    return cycled


def execute_run(
    config: RunConfig,
    hooks: RunHooks = NO_HOOKS,
    *,
    image_every: int = 0,
    flush_every_s: float = 0.5,
    warm: bool = True,
) -> RunResult:
    """Run ``config`` to its end in the calling thread and return the result.

    Args:
        config: the run configuration (its ``seed`` fixes the pixel noise).
        hooks: callbacks (see :class:`RunHooks`).
        image_every: attach the hand image to every N-th snapshot (0: never).
        flush_every_s: wall-clock interval of ``hooks.on_samples`` [s].
        warm: reuse this thread's compiled model and renderer (:func:`thread_resources`;
            they stay allocated for the thread's next run); False: fresh ones, freed
            at the end.

    Returns:
        How the run ended, with all its rows, events and summary. A run never raises
        for numerical trouble or a bad scene: it ends ``failed`` with a reason.
    """
    resources = thread_resources() if warm else None
    run = build_run(
        config, hooks, image_every=image_every, flush_every_s=flush_every_s, resources=resources
    )
    return run.execute()


def run_to_result(config: RunConfig) -> RunResult:
    """The pure form: a config in, its :class:`RunResult` (all rows) out, in this process.

    Safe to call from a Ray task or a ``concurrent.futures`` process: the argument
    and the result pickle, and the same config gives the same numbers in any process.
    """
    return execute_run(config)
