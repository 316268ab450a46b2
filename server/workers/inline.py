"""A stand-in for :class:`WorkerPool` that runs each run in a thread of this process.

For tests that patch the simulation in the test process (a patched function does not
reach a worker process) and for stepping through a run in a debugger. Same handle
interface and hooks as the process pool; not for serving.
"""

from __future__ import annotations

import threading
from typing import Any

from server.sim.config import RunConfig
from server.sim.run import ServoRun
from server.sim.types import Command, Snapshot
from server.workers.execute import NO_HOOKS, RunHooks, build_run
from server.workers.pool import PoolBase, RunHandle

__all__ = ["InlinePool"]


class _InlineHandle(RunHandle):
    """A :class:`RunHandle` whose run is a :class:`ServoRun` in a thread of this process."""

    run: ServoRun

    def submit(self, command: Command) -> None:
        if not self.done():
            self.run.submit(command)

    def _read(self, which: str) -> Snapshot | None:
        return self.run.snapshot if which == "latest" else self.run.image_snapshot


class InlinePool(PoolBase):
    """Runs every submitted run at once, each in its own thread (no queue, no processes)."""

    def __init__(self) -> None:
        self._jobs = 0
        self._lock = threading.Lock()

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
        """A handle whose run :meth:`start` starts (as :meth:`WorkerPool.prepare`)."""
        with self._lock:
            self._jobs += 1
            job = self._jobs
        handle = _InlineHandle(job, run_id, config, hooks)

        def relay(kind: str) -> Any:
            return lambda *args: handle._on_message(kind, args)

        handle.run = build_run(
            config,
            RunHooks(
                on_start=relay("started"),
                on_samples=relay("samples"),
                on_event=relay("event"),
                on_progress=relay("progress"),
            ),
            image_every=image_every,
            flush_every_s=flush_every_s,
        )
        return handle

    def start(self, handle: RunHandle) -> None:
        """Start the run's thread."""
        assert isinstance(handle, _InlineHandle)

        def body() -> None:
            try:
                result = handle.run.execute()
            except Exception as exc:  # what a dying worker would report
                handle._fail(f"internal error: {type(exc).__name__}: {exc}")
            else:
                handle._finish(result)

        threading.Thread(target=body, name=f"inline-{handle.run_id[:8]}", daemon=True).start()

    def ensure(self, size: int) -> None:
        """Nothing to keep warm."""

    def wait_ready(self, timeout_s: float = 60.0, count: int | None = None) -> bool:
        """Always ready."""
        return True

    def close(self, timeout_s: float = 10.0) -> None:
        """Nothing to close (runs end by themselves or by a stop)."""
