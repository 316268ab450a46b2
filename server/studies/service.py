"""The study service: validates, stores and executes studies; cancel, resume, delete.

Backends (each study runs in one thread of this service, which only hands out runs and
waits; the runs themselves execute elsewhere):

- ``local``: every run is an ordinary fast run submitted to the :class:`RunManager` with
  the study's id and its point, so it runs in the manager's workers like any other run.
  A study keeps up to ``manager.max_parallel + QUEUE_AHEAD`` of its runs in the manager:
  one waits in the manager's queue, so it starts the moment a worker frees (the manager
  starts it as it stores the end of the run before), not after the study's thread has
  woken and submitted it. The manager's FIFO queue orders the runs of several studies
  (and anyone else's) by submission, so studies take turns, and a run submitted meanwhile
  waits for at most one more run of each study than it would without the queued one; a
  realtime run has its own slot and passes them. A full queue (``QueueFull``) makes the
  study wait for a run's end.
  Cancel stops its queued run at once, then the running ones; at shutdown the manager
  stops the queued run too (``stopped``, so ``resume`` runs its point again).
- ``ray``: every run is a Ray task calling the same run function the workers call
  (:mod:`server.studies.ray_backend`); this service stores its rows, events and end.

Either way each run is an ordinary stored run with ``study_id`` and ``study_point``;
the study's own record holds the spec, its points, the status and times. A run that
fails (e.g. its worker was killed) fails alone, with its reason, and the study goes on.
At shutdown an unfinished study becomes ``interrupted`` (a crash: at the next start);
:meth:`StudyService.resume` runs only the points without a finished (or failed) run.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

from server.manager import LimitExceeded, ManagerClosed, QueueFull, RunManager
from server.sim.types import RunStatus
from server.store import RunNotFound, RunRecord, RunStore, StudyRecord, StudyStatus, new_run_id
from server.studies.spec import (
    StudyInvalid,
    StudyLimits,
    StudyPoint,
    StudySpec,
    expand,
)
from server.studies.table import StudyTable, latest_by_index, study_table

__all__ = [
    "Backend",
    "StudyNotFound",
    "StudyService",
    "StudyStateError",
    "StudyStillActive",
    "ray_available",
]

log = logging.getLogger(__name__)

Backend = Literal["local", "ray"]

CANCEL_REASON = "cancelled by request"
CANCELLED_RUN_REASON = "stopped: its study was cancelled"
SHUTDOWN_REASON = "server stopped before the study ended"
POLL_S = 0.5
"""How often a study's thread looks again when nothing told it to [s]."""

QUEUE_AHEAD = 1
"""Runs of a local study kept queued in the run manager beyond ``max_parallel`` [-]."""

RERUN_STATUSES = frozenset({RunStatus.STOPPED, RunStatus.INTERRUPTED})
"""A point whose run ended so is run again by ``resume`` (``failed`` too on request)."""


class StudyNotFound(RunNotFound):
    """No study with the given id (-> 404)."""


class StudyStateError(RuntimeError):
    """The study is in the wrong state for the request (-> 409).

    Attributes:
        problem: a stable name for clients; status: the study's status.
    """

    problem = "study_wrong_state"

    def __init__(self, message: str, status: StudyStatus | None = None) -> None:
        super().__init__(message)
        self.status = status


class StudyStillActive(StudyStateError):  # noqa: N818 - reads better at the call site
    """The study is queued or running (cancel it first)."""

    problem = "study_still_active"


class StudyNotActive(StudyStateError):  # noqa: N818 - reads better at the call site
    """The study has ended: it cannot be cancelled."""

    problem = "study_not_active"


def ray_available() -> bool:
    """Whether Ray is installed (``pip install pa10-servo[cluster]``)."""
    import importlib.util

    return importlib.util.find_spec("ray") is not None


@dataclass(eq=False)
class _Execution:
    """A study being executed by one thread of the service."""

    study_id: str
    spec: StudySpec
    backend: Backend
    todo: list[StudyPoint]
    cancel: threading.Event = field(default_factory=threading.Event)
    done: threading.Event = field(default_factory=threading.Event)
    thread: threading.Thread | None = None
    in_flight: list[str] = field(default_factory=list)  #: in the manager, oldest first


class StudyService:
    """Studies on top of a run manager (local backend) or Ray.

    Args:
        store: the run store (studies and their runs live there).
        manager: the run manager the local backend submits runs to.
        limits: what a study may ask for (runs, per-run and per-study samples).
        ray_address: the Ray cluster of the ``ray`` backend (None: ``RAY_ADDRESS``, else a
            local instance); ``ray_cpus``: CPUs of a local instance (None: all);
            ``ray_object_store_mb``: its object store [MB] (None: see
            :func:`server.studies.ray_backend.local_store_options`).
    """

    def __init__(
        self,
        store: RunStore,
        manager: RunManager,
        *,
        limits: StudyLimits | None = None,
        ray_address: str | None = None,
        ray_cpus: int | None = None,
        ray_object_store_mb: int | None = None,
    ) -> None:
        self._store = store
        self._manager = manager
        self.limits = limits or StudyLimits(
            max_duration_s=manager.max_duration_s, max_samples=manager.max_samples
        )
        self.ray_address = ray_address
        self.ray_cpus = ray_cpus
        self.ray_object_store_mb = ray_object_store_mb
        self._lock = threading.Lock()
        self._wake = threading.Condition(self._lock)
        self._changes = 0  # runs ended and cancels so far (lock held): a wait looks at it
        self._running: dict[str, _Execution] = {}
        self._closing = False
        self._started = False
        self._ray: Any = None  # server.studies.ray_backend.RayBackend, made on first use
        manager.subscribe(self._on_run_status)

    @property
    def store(self) -> RunStore:
        """The store of studies and runs."""
        return self._store

    # --- life cycle -------------------------------------------------------------------
    def start(self) -> None:
        """Mark studies a previous server left unfinished ``interrupted``."""
        for study_id in self._store.mark_studies_interrupted():
            log.warning("study %s was left unfinished by a previous server: interrupted", study_id)
        self._started = True

    def shutdown(self, timeout_s: float = 10.0) -> None:
        """Stop handing out runs; unfinished studies end ``interrupted`` (resume them later).

        Call before the manager's shutdown, which then stops the runs under way.
        """
        with self._lock:
            self._closing = True
            running = list(self._running.values())
            self._wake.notify_all()
        deadline = time.monotonic() + timeout_s
        for ex in running:
            ex.done.wait(max(0.0, deadline - time.monotonic()))
        if self._ray is not None:
            self._ray.close()

    # --- requests ---------------------------------------------------------------------
    def create(self, spec: StudySpec, backend: Backend = "local") -> tuple[str, int]:
        """Validate and store a study, then start it; returns (id, number of runs).

        Raises:
            StudyInvalid: the spec is refused (fields and values named).
            ManagerClosed: the server is shutting down.
        """
        self._check_backend(backend)
        points = expand(spec, self.limits, self._saved_preset)
        with self._lock:
            if self._closing or not self._started:
                raise ManagerClosed("the server is not accepting studies (shutting down?)")
        study_id = new_run_id()
        self._store.create_study(
            study_id,
            spec.name,
            spec.model_dump(mode="json", exclude_defaults=False),
            backend=backend,
            points=[p.stored() for p in points],
        )
        self._launch(study_id, spec, backend, points)
        return study_id, len(points)

    def cancel(self, study_id: str) -> StudyStatus:
        """Cancel a queued or running study: no new runs; runs under way stop.

        Raises:
            StudyNotFound: unknown id. StudyNotActive: it has ended already.
        """
        record = self.get(study_id)
        with self._lock:
            ex = self._running.get(study_id)
            if ex is not None:
                ex.cancel.set()
                self._changed_locked()
        if ex is None:
            raise StudyNotActive(
                f"study {study_id} is {record.status.value}: only a queued or running study "
                "can be cancelled",
                record.status,
            )
        ex.done.wait(30.0)
        return self.get(study_id).status

    def resume(self, study_id: str, *, retry_failed: bool = False) -> int:
        """Run the points of an ended study that have no finished run; returns how many.

        A point counts as done when its run finished (or failed, unless ``retry_failed``).
        The unfinished runs of the points run again are deleted (the new run replaces it).

        Raises:
            StudyNotFound: unknown id. StudyStillActive: it is queued or running.
            StudyInvalid: the spec no longer validates (e.g. a preset changed).
        """
        record = self.get(study_id)
        with self._lock:
            if study_id in self._running:
                raise StudyStillActive(f"study {study_id} is still running", record.status)
        spec = StudySpec.model_validate(record.spec)
        backend: Backend = "ray" if record.backend == "ray" else "local"
        self._check_backend(backend)
        points = expand(spec, self.limits, self._saved_preset)
        latest = latest_by_index(self._store.study_runs(study_id))
        again = set(RERUN_STATUSES) | ({RunStatus.FAILED} if retry_failed else set())
        todo: list[StudyPoint] = []
        stale: list[RunRecord] = []
        for p in points:
            run = latest.get(p.index)
            if run is None:
                todo.append(p)
            elif run.status in again:
                todo.append(p)
                stale.append(run)
            elif run.status.active and not self._manager.is_active(run.id):
                todo.append(p)  # a run row a crashed executor left behind
                stale.append(run)
        for run in stale:
            if not self._manager.is_active(run.id):
                self._store.delete_run(run.id)
        if not todo:
            self._store.set_study_status(study_id, StudyStatus.FINISHED, None)
            return 0
        self._store.set_study_status(study_id, StudyStatus.QUEUED)
        self._launch(study_id, spec, backend, todo)
        return len(todo)

    def delete(self, study_id: str) -> None:
        """Delete an ended study with all its runs.

        Raises:
            StudyNotFound: unknown id. StudyStillActive: it is queued or running, or one of
                its runs still is.
        """
        record = self.get(study_id)
        with self._lock:
            if study_id in self._running:
                raise StudyStillActive(
                    f"study {study_id} is {record.status.value}: cancel it first", record.status
                )
        active = [r.id for r in self._store.study_runs(study_id) if self._manager.is_active(r.id)]
        if active:
            raise StudyStillActive(f"study {study_id}: {len(active)} of its runs still run")
        self._store.delete_study(study_id)

    # --- reads ------------------------------------------------------------------------
    def get(self, study_id: str) -> StudyRecord:
        """The stored study; StudyNotFound if unknown."""
        record = self._store.get_study(study_id)
        if record is None:
            raise StudyNotFound(f"unknown study id {study_id!r}")
        return record

    def is_active(self, study_id: str) -> bool:
        """Whether the study's thread still hands out runs."""
        with self._lock:
            return study_id in self._running

    def progress(self, study_id: str) -> dict[str, Any]:
        """``{"total", "done", "finished", "failed", "stopped", "interrupted", "running",
        "queued", "pending", "elapsed_s", "eta_s"}`` [runs; s] of the study's points."""
        record = self.get(study_id)
        counts = {s.value: 0 for s in RunStatus}
        # one run per point: resume deletes the runs it replaces (SQL counts, no summaries)
        counts.update(self._store.study_counts(study_id))
        ended = sum(counts[s.value] for s in RunStatus if s.terminal)
        total = record.n_runs
        elapsed = _elapsed_s(record)
        eta = None
        if record.status.active and ended > 0 and elapsed is not None:
            eta = elapsed / ended * (total - ended)
        return {
            "total": total,
            "done": ended,
            **counts,
            "pending": max(0, total - sum(counts.values())),
            "elapsed_s": elapsed,
            "eta_s": eta,
        }

    def table(self, study_id: str) -> StudyTable:
        """The study's table (one row per run, in run order)."""
        record = self.get(study_id)
        spec = StudySpec.model_validate(record.spec)
        points = self._store.study_points(study_id)
        return study_table(spec, points, self._store.study_runs(study_id))

    def _saved_preset(self, name: str) -> dict[str, Any] | None:
        record = self._store.get_preset(name)
        return dict(record.config) if record is not None else None

    # --- execution --------------------------------------------------------------------
    def _check_backend(self, backend: str) -> None:
        if backend == "ray" and not ray_available():
            raise StudyInvalid(
                [
                    {
                        "loc": ["backend"],
                        "msg": "the ray backend needs Ray on this server: "
                        "pip install 'pa10-servo[cluster]'",
                        "type": "value_error",
                    }
                ]
            )
        if backend not in ("local", "ray"):
            raise StudyInvalid(
                [{"loc": ["backend"], "msg": "use 'local' or 'ray'", "type": "value_error"}]
            )

    def _launch(
        self, study_id: str, spec: StudySpec, backend: Backend, todo: list[StudyPoint]
    ) -> None:
        ex = _Execution(study_id, spec, backend, todo)
        with self._lock:
            if self._closing:
                raise ManagerClosed("the server is shutting down")
            self._running[study_id] = ex
        ex.thread = threading.Thread(
            target=self._study_thread, args=(ex,), name=f"study-{study_id[:8]}", daemon=True
        )
        ex.thread.start()

    def _study_thread(self, ex: _Execution) -> None:
        status: StudyStatus = StudyStatus.FAILED
        reason: str | None = "internal error"
        try:
            self._store.set_study_status(ex.study_id, StudyStatus.RUNNING)
            if ex.backend == "ray":
                self._run_ray(ex)
            else:
                self._run_local(ex)
            status, reason = self._final_status(ex)
        except Exception as exc:
            log.exception("study %s failed", ex.study_id)
            reason = f"{type(exc).__name__}: {exc}"
        finally:
            try:
                self._store.set_study_status(ex.study_id, status, reason)
            except Exception:
                log.exception("could not store the end of study %s", ex.study_id)
            with self._lock:
                self._running.pop(ex.study_id, None)
            ex.done.set()
            self._release_connection()

    def _final_status(self, ex: _Execution) -> tuple[StudyStatus, str | None]:
        if ex.cancel.is_set():
            return StudyStatus.CANCELLED, CANCEL_REASON
        with self._lock:
            closing = self._closing
        latest = latest_by_index(self._store.study_runs(ex.study_id))
        record = self.get(ex.study_id)
        if closing or len(latest) < record.n_runs:
            return StudyStatus.INTERRUPTED, SHUTDOWN_REASON
        statuses = [r.status for r in latest.values()]
        if any(s in RERUN_STATUSES for s in statuses):
            return StudyStatus.INTERRUPTED, "some runs were stopped before they ended: resume"
        n_failed = sum(s is RunStatus.FAILED for s in statuses)
        if statuses and n_failed == len(statuses):
            return StudyStatus.FAILED, f"all {n_failed} runs failed (see each run's reason)"
        if n_failed:
            return StudyStatus.FINISHED, f"{n_failed} of {len(statuses)} runs failed"
        return StudyStatus.FINISHED, None

    def _stopping(self, ex: _Execution) -> bool:
        return ex.cancel.is_set() or self._closing

    def _on_run_status(self, run_id: str, status: RunStatus) -> None:
        if status.terminal:
            with self._lock:
                self._changed_locked()

    def _changed_locked(self) -> None:
        """Something a study thread waits for happened (lock held): wake them."""
        self._changes += 1
        self._wake.notify_all()

    def _seen(self) -> int:
        """The changes so far: read before looking, then :meth:`_wait` for the next."""
        with self._lock:
            return self._changes

    def _wait(self, seen: int, timeout_s: float | None = None) -> None:
        """Wait for a change after ``seen``: none since, at most ``timeout_s`` [s] (POLL_S)."""
        with self._lock:
            if not self._closing and seen == self._changes:
                self._wake.wait(POLL_S if timeout_s is None else timeout_s)

    def _run_local(self, ex: _Execution) -> None:
        """Feed the points to the run manager, ``max_parallel + QUEUE_AHEAD`` at most at once."""
        pending = deque(ex.todo)
        width = max(1, self._manager.max_parallel) + QUEUE_AHEAD
        preset = ex.spec.base.preset
        while True:
            seen = self._seen()  # a run that ends from here on wakes the wait below
            ex.in_flight = [r for r in ex.in_flight if self._manager.is_active(r)]
            if self._stopping(ex) or not (pending or ex.in_flight):
                break
            while pending and len(ex.in_flight) < width and not self._stopping(ex):
                point = pending[0]
                try:
                    run_id = self._manager.submit(
                        point.config,
                        preset=preset,
                        study_id=ex.study_id,
                        study_point=point.stored(),
                    )
                except QueueFull:
                    break  # other runs fill the queue: try again when one ends
                except ManagerClosed:
                    return  # the server shuts down: the study ends interrupted
                except LimitExceeded as exc:  # the limits changed since it was validated
                    self._store_failed(ex, point, f"refused: {exc}")
                    pending.popleft()
                    continue
                pending.popleft()
                ex.in_flight.append(run_id)
            self._wait(seen)
        if ex.cancel.is_set():  # newest first: a queued run ends before a slot frees for it
            for run_id in reversed(ex.in_flight):
                with contextlib.suppress(Exception):  # it may have ended meanwhile
                    self._manager.stop(run_id)
            self._await_runs(ex, lambda r: self._manager.is_active(r))
        elif self._closing:
            pass  # the manager's shutdown stops the runs under way

    def _await_runs(self, ex: _Execution, active: Callable[[str], bool]) -> None:
        deadline = time.monotonic() + 30.0
        while True:
            seen = self._seen()
            if not any(active(r) for r in ex.in_flight) or time.monotonic() >= deadline:
                return
            self._wait(seen, timeout_s=0.1)

    def _store_failed(self, ex: _Execution, point: StudyPoint, reason: str) -> None:
        run_id = self._store.create_run(
            point.config.model_dump(mode="json"),
            ex.spec.base.preset,
            study_id=ex.study_id,
            study_point=point.stored(),
        )
        self._store.finish_run(run_id, RunStatus.FAILED, reason)

    def _run_ray(self, ex: _Execution) -> None:
        with self._lock:
            if self._ray is None:
                from server.studies.ray_backend import RayBackend

                self._ray = RayBackend(
                    address=self.ray_address,
                    num_cpus=self.ray_cpus,
                    object_store_mb=self.ray_object_store_mb,
                )
            backend = self._ray
        backend.run_study(
            self._store,
            study_id=ex.study_id,
            preset=ex.spec.base.preset,
            points=ex.todo,
            stopping=lambda: self._stopping(ex),
            cancelled=ex.cancel.is_set,
        )

    def _release_connection(self) -> None:
        try:
            self._store.release_connection()
        except Exception:
            log.exception("could not close a study thread's store connection")


def _elapsed_s(record: StudyRecord) -> float | None:
    from datetime import UTC, datetime

    if record.started_at is None:
        return None
    fmt = "%Y-%m-%dT%H:%M:%S.%fZ"
    start = datetime.strptime(record.started_at, fmt).replace(tzinfo=UTC)
    end = (
        datetime.strptime(record.ended_at, fmt).replace(tzinfo=UTC)
        if record.ended_at is not None
        else datetime.now(UTC)
    )
    return max(0.0, (end - start).total_seconds())
