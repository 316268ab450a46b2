"""The ``ray`` backend: a study's runs as Ray tasks on a local instance or a cluster.

Each task calls :func:`server.workers.run_to_result`, the run function every worker
process calls, so a config gives the same numbers here as in the local backend (its
``seed`` fixes the pixel noise). The driver (the server or the CLI) stores each run as it
ends: the row is created and marked running when the task is submitted; the samples,
events and end are written when its result arrives. A task whose worker dies fails its
run with the reason (``max_retries=0``: a run is never silently repeated).

Ray is an optional extra (``pip install 'pa10-servo[cluster]'``); nothing here imports it
before :class:`RayBackend` is made. Connecting: ``address`` (``--ray-address``), else the
usual ``RAY_ADDRESS``, else a local instance of ``num_cpus`` CPUs (no dashboard), whose
object store is sized to fit the free /dev/shm (:func:`local_store_options`). The
cluster's workers need pa10-servo installed (the same image or venv, see the Dockerfile).
"""

from __future__ import annotations

import contextlib
import logging
import os
import queue
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np

from server.sim.columns import sample_columns
from server.sim.config import RunConfig
from server.sim.types import RunStatus
from server.store import RunNotFound, RunStore
from server.studies.spec import StudyPoint

__all__ = ["RayBackend", "local_store_options", "ray_run"]

log = logging.getLogger(__name__)

ROWS_PER_WRITE = 5000
"""Sample rows stored per transaction when a task's result arrives [-]."""
WAIT_S = 0.5
"""How long the driver waits for a task to end before it looks at cancel/shutdown [s]."""
AGENT_GRACE_S = 15.0
"""How long the local instance's agents get to exit after shutdown before they are killed [s]."""
RAY_STORE_SHARE = 0.3
"""Ray's default object store: this share of the RAM [-]."""
STORE_MIN_BYTES = 80_000_000
"""Smallest object store this backend asks for (Ray's least is 75 MiB) [bytes]."""
STORE_IN_FILES_BYTES = 256_000_000
"""Object store of a local instance when /dev/shm cannot hold one: files this large, at
most, under the temp folder [bytes] (a result is at most ~100 MB: 200,000 rows of ~60
columns; Ray spills what does not fit)."""
CANCELLED_REASON = "stopped: its study was cancelled"
SHUTDOWN_REASON = "stopped: the server shut down"


def ray_run(config_json: dict[str, Any]) -> dict[str, Any]:
    """Body of a Ray task: run one config to its end in this worker, return plain data.

    Returns:
        ``{"status", "reason", "columns", "rows" (N, C) float64, "events": [(t_s, kind,
        payload)], "summary"}`` (the summary as JSON).
    """
    from server.workers import run_to_result

    result = run_to_result(RunConfig.model_validate(config_json))
    return {
        "status": RunStatus(result.status).value,
        "reason": result.reason,
        "columns": list(result.columns),
        "rows": np.asarray(result.rows, dtype=np.float64),
        "events": [(e.t_s, e.kind, dict(e.payload)) for e in result.events],
        "summary": result.summary.model_dump(mode="json") if result.summary else None,
    }


def local_store_options(
    object_store_mb: int | None, shm_free_bytes: int | None, ram_bytes: int
) -> dict[str, Any]:
    """The ``ray.init`` arguments of a local instance's object store.

    Ray keeps the store in /dev/shm when it fits there, else (with a long warning) in files
    under its temp folder; its default size is 30 % of the RAM, which a container's /dev/shm
    (64 MB unless ``--shm-size``) never holds. So by default the store is half the free
    /dev/shm (Ray's own size if that fits): in memory, with room left for the worker
    processes' snapshot slots. A /dev/shm too small for the least store Ray accepts gets a
    store of 256 MB in files under the temp folder, named (no warning: it is chosen).

    Args:
        object_store_mb: the setting ``ray_object_store_mb`` [MB]: that size, placed by Ray
            (None: as above).
        shm_free_bytes: free bytes of /dev/shm (None: no /dev/shm, e.g. not Linux: Ray's
            defaults).
        ram_bytes: the machine's RAM [bytes].
    """
    if object_store_mb is not None:
        return {"object_store_memory": object_store_mb * 1_000_000}
    if shm_free_bytes is None or shm_free_bytes >= RAY_STORE_SHARE * ram_bytes:
        return {}
    if shm_free_bytes // 2 >= STORE_MIN_BYTES:
        return {"object_store_memory": shm_free_bytes // 2}
    return {
        "object_store_memory": STORE_IN_FILES_BYTES,
        "_plasma_directory": tempfile.gettempdir(),
    }


def _shm_free_bytes() -> int | None:
    """Free bytes of /dev/shm (None where there is none: Ray's defaults apply)."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        return shutil.disk_usage("/dev/shm").free
    except OSError:
        return None


def _ram_bytes() -> int:
    try:
        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, ValueError, OSError):
        return 0


class RayBackend:
    """A connection to Ray (made at construction) that runs studies' points as tasks.

    Args:
        address: the cluster (``ray://…`` or ``host:port``); None: ``RAY_ADDRESS``, else
            a local instance.
        num_cpus: CPUs of a local instance (None: all of this machine's).
        object_store_mb: object store of a local instance [MB] (None: sized to fit the
            free /dev/shm, see :func:`local_store_options`).
    """

    def __init__(
        self,
        address: str | None = None,
        num_cpus: int | None = None,
        object_store_mb: int | None = None,
    ) -> None:
        import ray

        self._ray = ray
        self._owned = not ray.is_initialized()
        self._closed = threading.Event()
        self._owner: threading.Thread | None = None
        if self._owned:
            # ray.init starts the local instance's processes with a parent-death signal,
            # which Linux sends when the *thread* that started them ends: so a thread of
            # this backend starts them and lives until close(), not a study's thread
            ready: queue.SimpleQueue[BaseException | None] = queue.SimpleQueue()
            self._owner = threading.Thread(
                target=self._own,
                args=(address, num_cpus, object_store_mb, ready),
                name="ray-owner",
                daemon=True,
            )
            self._owner.start()
            failure = ready.get()
            if failure is not None:
                raise failure
        self._task = ray.remote(num_cpus=1, max_retries=0)(ray_run)

    def _own(
        self,
        address: str | None,
        num_cpus: int | None,
        object_store_mb: int | None,
        ready: queue.SimpleQueue[BaseException | None],
    ) -> None:
        kwargs: dict[str, Any] = {
            "include_dashboard": False,
            "log_to_driver": False,
            "configure_logging": False,
        }
        target = address or os.environ.get("RAY_ADDRESS") or None
        if target is None:
            kwargs["num_cpus"] = num_cpus or os.cpu_count() or 1
            store = local_store_options(object_store_mb, _shm_free_bytes(), _ram_bytes())
            kwargs.update(store)
            if "_plasma_directory" in store:
                log.info(
                    "Ray's object store: %d MB in files under %s (/dev/shm has %d MB free; "
                    "a larger /dev/shm, e.g. docker run --shm-size=1g, keeps it in memory)",
                    store["object_store_memory"] // 1_000_000,
                    store["_plasma_directory"],
                    (_shm_free_bytes() or 0) // 1_000_000,
                )
        try:
            self._ray.init(address=target, **kwargs)
        except BaseException as exc:
            ready.put(exc)
            return
        ready.put(None)
        self._closed.wait()
        agents = _children(self._raylet_pid())
        self._ray.shutdown()
        deadline = time.monotonic() + AGENT_GRACE_S
        while agents and time.monotonic() < deadline:
            agents = [pid for pid in agents if _alive(pid)]
            time.sleep(0.2)
        for pid in agents:
            with contextlib.suppress(OSError):
                os.kill(pid, signal.SIGKILL)

    @property
    def cpus(self) -> int:
        """CPUs of the cluster (at least 1)."""
        return max(1, int(self._ray.cluster_resources().get("CPU", 1)))

    def close(self, timeout_s: float = 30.0) -> None:
        """Disconnect (and stop a local instance this backend started).

        The raylet's agents (dashboard and runtime-env agent) should follow it when it
        stops; on a loaded machine they may not, so the ones still alive after
        ``AGENT_GRACE_S`` are killed (by pid: only this instance's).
        """
        self._closed.set()
        if self._owner is not None:
            self._owner.join(timeout_s)

    def _raylet_pid(self) -> int | None:
        try:
            node: Any = self._ray._private.worker._global_node
            return int(node.all_processes["raylet"][0].process.pid)
        except (AttributeError, KeyError, IndexError, TypeError):
            return None

    def run_study(
        self,
        store: RunStore,
        *,
        study_id: str,
        preset: str | None,
        points: Sequence[StudyPoint],
        stopping: Callable[[], bool],
        cancelled: Callable[[], bool],
    ) -> None:
        """Run ``points`` as tasks, at most one per cluster CPU at once; store each run.

        Returns when every point has run, or when ``stopping()`` turns true (the runs
        under way are cancelled and stored ``stopped``).
        """
        ray = self._ray
        width = self.cpus
        todo = list(points)
        todo.reverse()
        in_flight: dict[Any, tuple[str, StudyPoint]] = {}
        while todo or in_flight:
            if stopping():
                break
            while todo and len(in_flight) < width:
                point = todo.pop()
                run_id = store.create_run(
                    point.config.model_dump(mode="json"),
                    preset,
                    study_id=study_id,
                    study_point=point.stored(),
                )
                store.set_columns(run_id, sample_columns(point.config))
                store.mark_running(run_id)
                ref = self._task.remote(point.config.model_dump(mode="json"))
                in_flight[ref] = (run_id, point)
            ready, _ = ray.wait(list(in_flight), num_returns=1, timeout=WAIT_S)
            for ref in ready:
                run_id, _point = in_flight.pop(ref)
                try:
                    result = ray.get(ref)
                except Exception as exc:  # a crashed worker, a lost node, a task error
                    _finish(store, run_id, RunStatus.FAILED, _failure(exc))
                    continue
                _store_result(store, run_id, result)
        reason = CANCELLED_REASON if cancelled() else SHUTDOWN_REASON
        for ref, (run_id, _point) in in_flight.items():
            try:
                ray.cancel(ref, force=True)
            except Exception:  # ended meanwhile
                log.debug("could not cancel the task of run %s", run_id, exc_info=True)
            _finish(store, run_id, RunStatus.STOPPED, reason)


def _children(pid: int | None) -> list[int]:
    """The pids of ``pid``'s child processes (Linux /proc; elsewhere none)."""
    if pid is None or not os.path.isdir("/proc"):
        return []
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            with open(f"/proc/{entry}/stat", encoding="ascii", errors="replace") as f:
                fields = f.read().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if len(fields) > 1 and fields[1] == str(pid):
            out.append(int(entry))
    return out


def _alive(pid: int) -> bool:
    """Whether ``pid`` runs (a zombie does not)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii", errors="replace") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (OSError, IndexError):
        return False


def _failure(exc: BaseException) -> str:
    """A run's failure reason from a Ray exception (first line, named)."""
    text = str(exc).strip().splitlines()
    first = next((line for line in text if line.strip()), "")
    name = type(exc).__name__
    if "WorkerCrashed" in name or "died" in first.lower():
        return f"worker process died ({name}): {first[:200]}"
    return f"ray task failed ({name}): {first[:200]}"


def _finish(store: RunStore, run_id: str, status: RunStatus, reason: str | None) -> None:
    try:
        store.finish_run(run_id, status, reason)
    except (RunNotFound, ValueError):  # deleted, or ended meanwhile
        log.info("run %s: its end (%s) was not stored", run_id, status)


def _store_result(store: RunStore, run_id: str, result: dict[str, Any]) -> None:
    """Write a task's samples, events and end to its run."""
    try:
        record = store.get_run(run_id)
        if record is None:
            raise RunNotFound(run_id)
        rows = np.asarray(result["rows"], dtype=np.float64)
        if list(result["columns"]) != list(record.columns or ()):
            store.set_columns(run_id, result["columns"])
        for first in range(0, rows.shape[0], ROWS_PER_WRITE):
            store.append_samples(run_id, first, rows[first : first + ROWS_PER_WRITE])
        for t_s, kind, payload in result["events"]:
            store.append_event(run_id, t_s, kind, payload)
        store.finish_run(run_id, result["status"], result["reason"], result["summary"])
    except RunNotFound:
        log.info("run %s was deleted before its result arrived", run_id)
    except Exception as exc:
        log.exception("storing the result of run %s failed", run_id)
        _finish(store, run_id, RunStatus.FAILED, f"storing the run failed: {exc}")
