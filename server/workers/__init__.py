"""Runs in worker processes: one kind of worker for every run (fast, study, live realtime).

Public API (docs/CONTRACTS.md):

- :func:`run_to_result` ``(config) -> RunResult``: the pure run function, in this
  process (a Ray task or a process-pool job calls it); same config, same numbers.
- :func:`execute_run` ``(config, hooks, *, image_every, flush_every_s)``: the same with
  callbacks (:class:`RunHooks`); :func:`build_run` when another thread sends commands.
- :class:`WorkerPool` ``(size)``: warm worker processes; ``submit(run_id, config, *,
  hooks, image_every, flush_every_s, return_rows) -> RunHandle``; ``close()``.
- :class:`RunHandle`: ``stop()``, ``pause()``, ``resume()``, ``set(changes)``,
  ``snapshot()``, ``image_snapshot()`` (latest wins), ``paused``, ``progress``,
  ``wait()``, ``result()``. A worker that dies fails its run with the reason
  (``worker process died: signal 9 (SIGKILL)``) and is replaced.
- :func:`shared_pool` ``(size)``: the process-wide pool the run manager borrows.
"""

from server.workers.execute import RunHooks, build_run, execute_run, run_to_result
from server.workers.pool import (
    DEFAULT_SLOT_CAPACITY,
    RunHandle,
    WorkerPool,
    default_start_method,
    exit_reason,
    shared_pool,
)

__all__ = [
    "DEFAULT_SLOT_CAPACITY",
    "RunHandle",
    "RunHooks",
    "WorkerPool",
    "build_run",
    "default_start_method",
    "execute_run",
    "exit_reason",
    "run_to_result",
    "shared_pool",
]
