"""SQLite run store: runs, per-cycle samples and events (stdlib sqlite3, WAL)."""

from __future__ import annotations

import contextlib
import enum
import functools
import json
import logging
import re
import shutil
import sqlite3
import threading
import uuid
import weakref
from collections.abc import Callable, Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path
from typing import Any, TypeVar

import numpy as np
from pydantic import BaseModel

from server.reserve import SpaceReserve, format_bytes
from server.sim.types import ACTIVE_STATUSES, TERMINAL_STATUSES, RunStatus

log = logging.getLogger(__name__)
T = TypeVar("T")

SCHEMA_VERSION = 4
DELETE_CHUNK_BYTES = 4_000_000
"""Most sample bytes one transaction of a delete frees (its WAL: a fraction of the reserve)."""
RECLAIM_STEPS = 32
"""Most incremental-vacuum steps after one write on a full disk."""
RESERVE_FOR_DELETES = 2
"""Parts of the disk reserve (of 4) that only deletes and start-up may use."""
RESERVE_DISK_SHARE = 0.1
"""Largest share of the data disk's size the reserve takes (a small disk gets less) [-]."""
INTERRUPTED_REASON = "server stopped before the run ended"
_F8 = np.dtype("<f8")
_RUN_ID = re.compile(r"[0-9a-f]{32}")
_RUN_FIELDS = "id, preset, status, config_json, columns_json, created_at, started_at, ended_at, "
_RUN_FIELDS += "reason, summary_json, n_samples, study_id, study_point_json"
_VISIBLE = "deleting_at IS NULL"
"""SQL: the run is not being deleted (a run being deleted is never shown, nor written)."""
_STATUS_SQL = ", ".join(f"'{s.value}'" for s in RunStatus)
_ACTIVE_SQL = ", ".join(sorted(f"'{s.value}'" for s in ACTIVE_STATUSES))


class StudyStatus(enum.StrEnum):
    """Life cycle of a study: queued → running → finished | cancelled | failed.

    ``interrupted``: the server stopped while the study was queued or running (its ended
    runs are kept; ``resume`` runs the rest). The values are stored and sent as they are.
    """

    QUEUED = "queued"
    RUNNING = "running"
    FINISHED = "finished"
    CANCELLED = "cancelled"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def active(self) -> bool:
        """True while the study is queued or running."""
        return self in (StudyStatus.QUEUED, StudyStatus.RUNNING)


_STUDY_STATUS_SQL = ", ".join(f"'{s.value}'" for s in StudyStatus)
_STUDY_FIELDS = "id, name, status, spec_json, backend, n_runs, created_at, started_at, "
_STUDY_FIELDS += "ended_at, reason"
STUDY_INTERRUPTED_REASON = "server stopped before the study ended"

#: Schema statements by target version; entry N upgrades a database at version N - 1.
MIGRATIONS: dict[int, tuple[str, ...]] = {
    1: (
        f"""CREATE TABLE runs (id TEXT PRIMARY KEY, preset TEXT,
            status TEXT NOT NULL CHECK (status IN ({_STATUS_SQL})),
            config_json TEXT NOT NULL, columns_json TEXT, created_at TEXT NOT NULL,
            started_at TEXT, ended_at TEXT, reason TEXT, summary_json TEXT,
            n_samples INTEGER NOT NULL DEFAULT 0)""",
        "CREATE INDEX runs_created ON runs (created_at)",
        "CREATE INDEX runs_status_created ON runs (status, created_at)",
        """CREATE TABLE samples (
            run_id TEXT NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
            k INTEGER NOT NULL, "values" BLOB NOT NULL,
            PRIMARY KEY (run_id, k)) WITHOUT ROWID""",
        """CREATE TABLE events (
            run_id TEXT NOT NULL REFERENCES runs (id) ON DELETE CASCADE,
            seq INTEGER NOT NULL, t_s REAL, wall_time TEXT NOT NULL, kind TEXT NOT NULL,
            payload_json TEXT NOT NULL, PRIMARY KEY (run_id, seq)) WITHOUT ROWID""",
    ),
    2: (
        """CREATE TABLE presets (name TEXT PRIMARY KEY, description TEXT NOT NULL,
            config_json TEXT NOT NULL, created_at TEXT NOT NULL) WITHOUT ROWID""",
    ),
    3: (
        "ALTER TABLE runs ADD COLUMN study_id TEXT",
        "ALTER TABLE runs ADD COLUMN study_point_json TEXT",
        "CREATE INDEX runs_study ON runs (study_id)",
        f"""CREATE TABLE studies (id TEXT PRIMARY KEY, name TEXT NOT NULL,
            status TEXT NOT NULL CHECK (status IN ({_STUDY_STATUS_SQL})),
            spec_json TEXT NOT NULL, backend TEXT NOT NULL, n_runs INTEGER NOT NULL,
            created_at TEXT NOT NULL, started_at TEXT, ended_at TEXT, reason TEXT,
            points_json TEXT NOT NULL)""",
        "CREATE INDEX studies_created ON studies (created_at)",
    ),
    # a delete first marks the run (one transaction), then frees its samples in chunks: a
    # crash in between leaves a marked run, hidden from every read, whose delete the next
    # opening of the store finishes
    4: (
        "ALTER TABLE runs ADD COLUMN deleting_at TEXT",
        "CREATE INDEX runs_deleting ON runs (deleting_at) WHERE deleting_at IS NOT NULL",
    ),
}


class StoreError(RuntimeError):
    """A run-store failure that is not a bad argument (closed store, newer schema...)."""


class StoreFullError(StoreError):
    """The database or its disk is full; the failed write was rolled back.

    Attributes:
        free_bytes: free space on the data disk when it happened [bytes] (None: unknown).
        needed_bytes: free space the store needs before it takes new data again [bytes].
    """

    def __init__(
        self, message: str, free_bytes: int | None = None, needed_bytes: int | None = None
    ) -> None:
        super().__init__(message)
        self.free_bytes = free_bytes
        self.needed_bytes = needed_bytes


class RunNotFound(KeyError):  # noqa: N818 - name fixed by the API
    """No run with the given id exists in the store."""

    def __str__(self) -> str:
        return str(self.args[0]) if self.args else "run not found"


ForgetHook = Callable[[str], None]
"""``hook(id)``: the store forgot run (or study) ``id``: deleted it, or changed what was
stored of it (an end, a study's status) so that whatever a process keeps derived from it
(a cached figure, a validated config) is stale and must go. Called after the write's
commit, outside the store's lock, from the writing thread; an exception is logged."""


@dataclass(frozen=True)
class RunRecord:
    """One stored run. Times are fixed-width ISO-8601 UTC, ``2025-01-31T12:00:00.000000Z``.

    ``config`` and ``summary`` are decoded from their stored JSON when first read (most of
    a record's reading time otherwise, and a caller that has them validated already, e.g.
    GET /api/runs, never reads them).
    """

    id: str  #: store-generated id: uuid4 as 32 lowercase hex digits
    preset: str | None  #: preset the config came from
    status: RunStatus  #: the run's life-cycle status
    config_json: str  #: the run configuration as stored (JSON; decoded: ``config``)
    columns: tuple[str, ...] | None  #: sample column names in row order; None until set
    created_at: str  #: creation time
    started_at: str | None  #: time the run was marked running
    ended_at: str | None  #: time the run reached a terminal status
    reason: str | None  #: why the run ended (free text)
    summary_json: str | None  #: the summary as stored (JSON; decoded: ``summary``)
    n_samples: int  #: number of stored sample rows (control cycles)
    study_id: str | None = None  #: the study this run belongs to, if any
    #: its point in the study: ``{"index", "repeat", "params"}`` (None: not a study run)
    study_point: dict[str, Any] | None = None

    @functools.cached_property
    def config(self) -> dict[str, Any]:
        """The run configuration as given to create_run."""
        config: dict[str, Any] = json.loads(self.config_json)
        return config

    @functools.cached_property
    def summary(self) -> dict[str, Any] | None:
        """The summary metrics written when the run ended (None: none)."""
        summary: dict[str, Any] | None = _loads(self.summary_json)
        return summary


@dataclass(frozen=True)
class StudyRecord:
    """One stored study (times as in :class:`RunRecord`)."""

    id: str  #: 32 lowercase hex digits, like a run id
    name: str  #: the spec's name
    status: StudyStatus  #: the study's life-cycle status
    spec: dict[str, Any]  #: the study spec as submitted (JSON)
    backend: str  #: 'local' | 'ray'
    n_runs: int  #: runs the spec expands to [-]
    created_at: str  #: creation time
    started_at: str | None  #: time the study started running
    ended_at: str | None  #: time it reached a final status
    reason: str | None  #: why it ended (free text)


@dataclass(frozen=True)
class EventRecord:
    """One event of a run."""

    run_id: str  #: owning run
    seq: int  #: per-run sequence number 0, 1, 2, ... in append order
    t_s: float | None  #: simulation time of the event [s]
    wall_time: str  #: wall-clock time of the append (ISO-8601 UTC, as RunRecord)
    kind: str  #: short event kind, e.g. "target_changed"
    payload: dict[str, Any]  #: event data


@dataclass(frozen=True)
class PresetRecord:
    """A run configuration saved under a name (by a user; the built-in cases live in code)."""

    name: str  #: unique name
    description: str  #: what it is for (free text)
    config: dict[str, Any]  #: the full run configuration, as saved
    created_at: str  #: when it was saved (ISO-8601 UTC, as RunRecord)


class PresetExists(ValueError):  # noqa: N818 - reads as the condition it reports
    """A preset with that name is already saved."""


def new_run_id() -> str:
    """A new run id: a uuid4 as 32 lowercase hex digits."""
    return uuid.uuid4().hex


def utc_now() -> str:
    """Return the current UTC time as ``YYYY-MM-DDTHH:MM:SS.ffffffZ``."""
    return datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def _json_default(obj: Any) -> Any:
    if isinstance(obj, np.generic):
        return obj.item()
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, tuple | set | frozenset):
        return list(obj)
    if isinstance(obj, BaseModel):  # e.g. a RunSummary
        return obj.model_dump(mode="json")
    if isinstance(obj, Mapping):
        return dict(obj)
    raise TypeError(f"value of type {type(obj).__name__} is not JSON serialisable")


def _dumps(obj: Any) -> str:
    return json.dumps(obj, default=_json_default, separators=(",", ":"))


def _loads(text: str | None) -> Any:
    return None if text is None else json.loads(text)


def _check_status(status: str, allowed: Iterable[RunStatus] = RunStatus) -> RunStatus:
    """``status`` as a RunStatus; ValueError naming the allowed values if it is not one."""
    names = sorted(s.value for s in allowed)
    if status not in names:
        raise ValueError(f"status must be one of {', '.join(names)}; got {status!r}")
    return RunStatus(status)


def _is_full(exc: sqlite3.OperationalError) -> bool:
    code = getattr(exc, "sqlite_errorcode", None)
    return code == sqlite3.SQLITE_FULL or "database or disk is full" in str(exc)


def _row_to_run(r: tuple[Any, ...]) -> RunRecord:
    cols = _loads(r[4])
    columns = tuple(cols) if cols is not None else None
    status = RunStatus(r[2])
    return RunRecord(
        r[0], r[1], status, r[3], columns, r[5], r[6], r[7], r[8], r[9], r[10], r[11], _loads(r[12])
    )


def _row_to_study(r: tuple[Any, ...]) -> StudyRecord:
    status = StudyStatus(r[2])
    return StudyRecord(r[0], r[1], status, json.loads(r[3]), r[4], r[5], r[6], r[7], r[8], r[9])


def _decode_rows(blobs: Sequence[bytes], width: int) -> np.ndarray:
    if not blobs:
        return np.empty((0, width), dtype=np.float64)
    flat = np.frombuffer(b"".join(blobs), dtype=_F8)
    return flat.reshape(len(blobs), width).astype(np.float64)


class _Connection(sqlite3.Connection):
    """A connection the store can hold weakly (see ``RunStore._conns``)."""


class RunStore:
    """Thread-safe store of runs in one SQLite file.

    Each thread gets its own connection (WAL journal, ``synchronous=NORMAL``,
    foreign keys on), so readers never wait for the writer. Writes are
    serialised by an in-process lock plus ``BEGIN IMMEDIATE`` (against other
    processes) and are atomic: a failed write is rolled back entirely. The
    database path must come from server settings, never from a client.

    Forgetting: every write that deletes a run or a study, or changes what was stored of
    one after the fact (a run's end, a study's status), calls the store's forget hooks
    (:data:`ForgetHook`) with the id once it is committed, so that a process's caches of
    stored runs subscribe in one place instead of each route that deletes remembering
    each cache. A delete calls them as soon as the run is hidden (before its samples go).

    A full disk: the store keeps ``reserve_bytes`` of disk space in a file beside the
    database (`server.reserve.SpaceReserve`). Deleting a run, ending a run and the
    start-up writes (schema, `mark_interrupted`) release it when they hit a full disk and
    try again, so they always work; until the disk has room for the reserve again, every
    other write is refused at once with StoreFullError (saying how much space is needed),
    so that nothing but deletes uses the released space. New databases use incremental
    auto-vacuum: a delete gives its pages back to the file system.

    Args:
        path: Database file; its parent directory is created if missing.
        timeout_s: How long a write waits for another process's lock [s].
        reserve_bytes: Disk space held in reserve [bytes] (0: none).
        forget_hooks: The forget hooks, set before the store finishes the deletes a
            crash interrupted (more: :meth:`add_forget_hook`).
    """

    def __init__(
        self,
        path: Path,
        timeout_s: float = 10.0,
        reserve_bytes: int = 0,
        *,
        forget_hooks: Iterable[ForgetHook] = (),
    ) -> None:
        self.path = Path(path)
        self._forget_hooks: tuple[ForgetHook, ...] = tuple(forget_hooks)
        self._timeout_s = timeout_s
        self._local = threading.local()
        self._write_lock = threading.Lock()
        self._conns_lock = threading.Lock()
        # weak: a thread that ends (e.g. a request thread of the server's pool) drops its
        # thread-local connection, which then closes with its file descriptors
        self._conns: weakref.WeakSet[sqlite3.Connection] = weakref.WeakSet()
        self._closed = False
        self.path.parent.mkdir(parents=True, exist_ok=True)
        try:
            disk = shutil.disk_usage(self.path.parent).total
        except OSError:
            disk = reserve_bytes
        size = min(int(reserve_bytes), int(disk * RESERVE_DISK_SHARE))
        self.reserve = SpaceReserve(self.path.with_name(self.path.name + ".reserve"), size)
        self._wal_pages = max(16, min(1000, size // 4096 // 4)) if size else 1000
        self._degraded = False  # the reserve is released: only privileged writes run
        self._privileged(self._migrate)
        self.finish_deletes()
        if not self.reserve.make():  # a full disk (e.g. its reserve was used before a restart)
            self._degraded = True
            log.warning(
                "the data disk has no room for the %s reserve: new data is refused until "
                "runs are deleted or disk space is freed",
                format_bytes(self.reserve.size_bytes),
            )

    def add_forget_hook(self, hook: ForgetHook) -> None:
        """Call ``hook(id)`` whenever the store forgets a run or study (:data:`ForgetHook`)."""
        with self._conns_lock:
            self._forget_hooks = (*self._forget_hooks, hook)

    def _forget(self, ids: Iterable[str]) -> None:
        """Tell the forget hooks about ``ids`` (after the write; never raises)."""
        hooks = self._forget_hooks
        for forgotten in ids:
            for hook in hooks:
                try:
                    hook(forgotten)
                except Exception:
                    log.exception("a forget hook failed for %s", forgotten)

    @property
    def degraded(self) -> bool:
        """Whether the disk was full and the reserve is not back yet (new data refused)."""
        return self._degraded

    def needed_bytes(self) -> int:
        """Free disk space the store needs before it takes new data again [bytes]."""
        return 2 * self.reserve.size_bytes

    def _full_error(self, what: str, cause: object) -> StoreFullError:
        free, needed = self.reserve.free_bytes(), self.needed_bytes()
        return StoreFullError(
            f"run store {self.path.name} is full while {what} ({cause}); nothing was written. "
            f"{format_bytes(free)} free on its disk; it needs {format_bytes(needed)} free to "
            f"store new data ({format_bytes(self.reserve.size_bytes)} of it held in reserve so "
            "that deleting runs and restarting always work): delete runs "
            "(DELETE /api/runs/<id>) or free disk space",
            free_bytes=free,
            needed_bytes=needed,
        )

    def _recover_locked(self) -> bool:
        """Leave degraded mode if the disk has room for the reserve again (write lock held)."""
        if not self._degraded:
            return True
        if self.reserve.free_bytes() >= self.needed_bytes() and self.reserve.make():
            self._degraded = False
            log.warning("the data disk has room again: the store takes new data")
        return not self._degraded

    def _privileged(self, write: Callable[[], T], keep_parts: int = 0) -> T:
        """Run ``write`` (a delete, a run's end, a start-up write); on a full disk release
        a part of the reserve (leaving ``keep_parts``) and run it once more. Then give freed
        pages back to the disk."""
        try:
            result = write()
        except StoreFullError:
            with self._write_lock:
                released = self.reserve.release(keep_parts)
                if released:
                    self._degraded = True
            if not released:
                raise
            result = write()
            self._checkpoint()  # the WAL's new pages into the file while there is room
        if self._degraded:
            self._reclaim()
        return result

    def _reclaim(self) -> None:
        """Give freed pages back to the file system in small steps; take the reserve back
        once it fits.

        Each step (an incremental vacuum of a fraction of the reserve, then a passive
        checkpoint) writes into the WAL the previous step left, so the WAL file does not
        grow; it is truncated only when that makes room for the reserve. Truncating it
        otherwise would make the next delete grow it again, on a full disk.
        """
        conn = self._conn()
        page = int(conn.execute("PRAGMA page_size").fetchone()[0])
        step = max(8, self.reserve.size_bytes // page // 4)
        with self._write_lock:
            for _ in range(RECLAIM_STEPS):
                try:
                    if not conn.execute("PRAGMA freelist_count").fetchone()[0]:
                        break
                    # executescript steps the pragma to its end (execute frees one page)
                    conn.executescript(f"PRAGMA incremental_vacuum({step});")
                    conn.execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()
                except sqlite3.Error as exc:  # best effort: e.g. no room to move pages
                    log.info("giving space back failed: %s", exc)
                    break
            wal = self.path.with_name(self.path.name + "-wal")
            try:
                wal_bytes = wal.stat().st_size
            except OSError:
                wal_bytes = 0
            if self.reserve.free_bytes() + wal_bytes >= self.needed_bytes():
                with contextlib.suppress(sqlite3.Error):
                    conn.execute("PRAGMA wal_checkpoint(TRUNCATE)").fetchall()
            self._recover_locked()

    def _conn(self) -> sqlite3.Connection:
        """Return this thread's connection, opening it on first use."""
        if self._closed:
            raise StoreError("run store is closed")
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            conn = sqlite3.connect(
                self.path,
                timeout=self._timeout_s,
                isolation_level=None,
                check_same_thread=False,
                factory=_Connection,
            )
            pragmas = ("journal_mode=WAL", "synchronous=NORMAL")
            try:
                # auto_vacuum first: it takes effect only in a new file; set only where it is
                # not so already, since setting it writes (and fails on a full disk, which
                # would leave a new thread's connection unable to read)
                if conn.execute("PRAGMA auto_vacuum").fetchone()[0] != 2:  # 2: incremental
                    conn.execute("PRAGMA auto_vacuum=INCREMENTAL")
                # secure_delete (on in some SQLite builds) would zero every freed page in
                # the WAL: a delete would need as much free disk as the run it frees
                for pragma in (*pragmas, "foreign_keys=ON", "secure_delete=FAST"):
                    conn.execute(f"PRAGMA {pragma}")
                # new pages wait in the WAL until a checkpoint copies them into the file,
                # which then grows: keep that under a quarter of the reserve
                conn.execute(f"PRAGMA wal_autocheckpoint = {self._wal_pages}")
            except sqlite3.OperationalError as exc:  # e.g. a WAL recovery on a full disk
                conn.close()
                if _is_full(exc):
                    raise self._full_error("opening the database", exc) from exc
                raise
            with self._conns_lock:  # close() may have run meanwhile: never outlive it
                if self._closed:
                    conn.close()
                    raise StoreError("run store is closed")
                self._conns.add(conn)
            self._local.conn = conn
        return conn

    @contextmanager
    def _write(self, what: str, *, privileged: bool = False) -> Iterator[sqlite3.Connection]:
        """Run the body as one write transaction, rolled back on any error.

        While the store is degraded (its reserve released on a full disk) only
        ``privileged`` writes run; any other raises StoreFullError without touching SQLite.
        """
        conn = self._conn()
        with self._write_lock:
            if not privileged and not self._recover_locked():
                raise self._full_error(what, "the disk reserve is in use")
            try:
                conn.execute("BEGIN IMMEDIATE")
                yield conn
                conn.execute("COMMIT")
            except BaseException as exc:
                if conn.in_transaction:
                    conn.execute("ROLLBACK")
                if isinstance(exc, sqlite3.OperationalError) and _is_full(exc):
                    raise self._full_error(what, exc) from exc
                raise

    def _migrate(self) -> None:
        with self._write("creating the schema", privileged=True) as conn:
            version = conn.execute("PRAGMA user_version").fetchone()[0]
            if version > SCHEMA_VERSION:
                raise StoreError(
                    f"database schema version {version} is newer than this code supports"
                    f" ({SCHEMA_VERSION})"
                )
            for target in range(version + 1, SCHEMA_VERSION + 1):
                for statement in MIGRATIONS[target]:
                    conn.execute(statement)
                conn.execute(f"PRAGMA user_version = {int(target)}")

    def close(self) -> None:
        """Close all connections; later calls raise StoreError. Stop workers first."""
        with self._conns_lock:
            self._closed = True
            conns, self._conns = list(self._conns), weakref.WeakSet()
        for conn in conns:
            conn.close()

    def release_connection(self) -> None:
        """Close the calling thread's connection, if any (call before a short-lived thread ends).

        Without this every finished thread would keep its connection (and file
        descriptors) open until :meth:`close`. The next call from the same
        thread opens a new connection.
        """
        conn: sqlite3.Connection | None = getattr(self._local, "conn", None)
        if conn is None:
            return
        self._local.conn = None
        with self._conns_lock:
            self._conns.discard(conn)
        conn.close()

    def __enter__(self) -> RunStore:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def _fetch_run(self, conn: sqlite3.Connection, run_id: str) -> RunRecord:
        row = conn.execute(
            f"SELECT {_RUN_FIELDS} FROM runs WHERE id = ? AND {_VISIBLE}", (run_id,)
        ).fetchone()
        if row is None:
            raise RunNotFound(f"unknown run id {run_id!r}")
        return _row_to_run(row)

    def create_run(
        self,
        config: Mapping[str, Any],
        preset: str | None = None,
        status: RunStatus | str = RunStatus.QUEUED,
        run_id: str | None = None,
        *,
        study_id: str | None = None,
        study_point: Mapping[str, Any] | None = None,
    ) -> str:
        """Create a run from a JSON-serialisable config and return its id.

        Args:
            run_id: the id to use (32 lowercase hex digits, see :func:`new_run_id`);
                default: a new one.
            study_id: the study the run belongs to (its point: ``study_point``, JSON).
        """
        st = _check_status(status)
        if run_id is None:
            run_id = new_run_id()
        elif not _RUN_ID.fullmatch(run_id):
            raise ValueError(f"run_id must be 32 lowercase hex digits; got {run_id!r}")
        now = utc_now()
        started = now if st is RunStatus.RUNNING else None
        ended = now if st.terminal else None
        point = None if study_point is None else _dumps(dict(study_point))
        row = (run_id, preset, st.value, _dumps(dict(config)), now, started, ended, study_id, point)
        with self._write(f"creating run {run_id}") as conn:
            conn.execute(
                "INSERT INTO runs (id, preset, status, config_json, created_at, started_at,"
                " ended_at, study_id, study_point_json) VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?)",
                row,
            )
        return run_id

    def set_columns(self, run_id: str, columns: Sequence[str]) -> None:
        """Set the sample column names (row order); fixed once samples exist.

        Raises:
            ValueError: Empty, duplicate or non-string names, or other columns
                for a run that already has samples.
        """
        cols = list(columns)
        valid = all(isinstance(c, str) and c for c in cols) and len(set(cols)) == len(cols)
        if not cols or not valid:
            raise ValueError("columns must be a non-empty sequence of unique non-empty strings")
        with self._write(f"setting the columns of run {run_id}") as conn:
            run = self._fetch_run(conn, run_id)
            if run.n_samples and run.columns != tuple(cols):
                raise ValueError(f"run {run_id} already has samples with other columns")
            conn.execute("UPDATE runs SET columns_json = ? WHERE id = ?", (_dumps(cols), run_id))

    def _update_active(
        self, run_id: str, verb: str, sets: str, args: tuple[Any, ...], privileged: bool = False
    ) -> None:
        """Apply ``UPDATE runs SET <sets>`` to a run that is still queued or running."""
        with self._write(f"{verb} run {run_id}", privileged=privileged) as conn:
            status = self._fetch_run(conn, run_id).status
            if not status.active:
                raise ValueError(f"cannot {verb} run {run_id}: status is already {status.value!r}")
            conn.execute(f"UPDATE runs SET {sets} WHERE id = ?", (*args, run_id))

    def mark_running(self, run_id: str) -> None:
        """Set a 'queued' (or 'running') run to 'running'; ValueError if it has ended."""
        sets = f"status = '{RunStatus.RUNNING.value}', started_at = COALESCE(started_at, ?)"
        self._update_active(run_id, "start", sets, (utc_now(),))

    def finish_run(
        self,
        run_id: str,
        status: RunStatus | str,
        reason: str | None = None,
        summary: Mapping[str, Any] | BaseModel | None = None,
    ) -> None:
        """End a queued/running run with a terminal status, reason and summary metrics.

        Args:
            summary: a RunSummary, or a JSON-able mapping.

        Raises:
            ValueError: ``status`` is not in TERMINAL_STATUSES, or the run has already ended.
        """
        st = _check_status(status, TERMINAL_STATUSES)
        summary_json = None if summary is None else _dumps(summary)
        sets = "status = ?, reason = ?, summary_json = ?, ended_at = ?"
        args = (st.value, reason, summary_json, utc_now())
        # a run's end may use the reserve too, but never its last RESERVE_FOR_DELETES parts
        self._privileged(
            lambda: self._update_active(run_id, "finish", sets, args, True), RESERVE_FOR_DELETES
        )
        self._forget((run_id,))  # its summary and end are new

    def get_run(self, run_id: str) -> RunRecord | None:
        """Return the run, or None if the id is unknown."""
        try:
            return self._fetch_run(self._conn(), run_id)
        except RunNotFound:
            return None

    def list_runs(
        self,
        status: RunStatus | str | None = None,
        limit: int = 100,
        offset: int = 0,
        *,
        study_id: str | None = None,
    ) -> list[RunRecord]:
        """Return runs newest first, optionally only those with the given status / study."""
        conds = [_VISIBLE]
        args_t: tuple[str, ...] = ()
        if status is not None:
            conds.append("status = ?")
            args_t += (_check_status(status).value,)
        if study_id is not None:
            conds.append("study_id = ?")
            args_t += (study_id,)
        where = f"WHERE {' AND '.join(conds)}"
        if limit < 0 or offset < 0:
            raise ValueError("limit and offset must be >= 0")
        rows = self._conn().execute(
            f"SELECT {_RUN_FIELDS} FROM runs {where}"
            " ORDER BY created_at DESC, rowid DESC LIMIT ? OFFSET ?",
            (*args_t, limit, offset),
        )
        return [_row_to_run(r) for r in rows]

    def delete_run(self, run_id: str) -> bool:
        """Delete a run with its samples and events; False if it did not exist.

        Crash-safe and works on a full disk (see the class docs). One transaction marks
        the run deleting: from then on no read shows it and no write reaches it. Then
        :meth:`_purge` frees its samples in chunks and deletes its row (and events). A
        crash (kill -9, power loss) in between leaves the run marked: the next opening of
        the store finishes the delete, and nothing half-deleted is ever shown.
        """

        def mark() -> bool:
            with self._write(f"deleting run {run_id}", privileged=True) as conn:
                cur = conn.execute(
                    f"UPDATE runs SET deleting_at = ? WHERE id = ? AND {_VISIBLE}",
                    (utc_now(), run_id),
                )
                return bool(cur.rowcount)

        if not self._privileged(mark):
            return False
        self._forget((run_id,))  # hidden from now on: nothing derived from it may be served
        self._purge(run_id)
        return True

    def _purge(self, run_id: str) -> None:
        """Delete a run marked deleting: its samples, then its row (with its events).

        Deleting a row writes its page to the WAL, so the samples go in chunks from the
        last cycle backwards, each its own transaction followed by a checkpoint: the WAL
        never grows past one chunk (a fraction of the reserve), however long the run.
        """
        row = (
            self._conn().execute("SELECT columns_json FROM runs WHERE id = ?", (run_id,)).fetchone()
        )
        width = len(_loads(row[0]) or ()) if row is not None else 0
        budget = min(self.reserve.size_bytes or DELETE_CHUNK_BYTES, DELETE_CHUNK_BYTES)
        chunk_rows = max(16, budget // 8 // (8 * width + 64))
        while width and self._privileged(lambda: self._delete_chunk(run_id, chunk_rows)):
            self._checkpoint()

        def delete() -> None:
            with self._write(f"deleting run {run_id}", privileged=True) as conn:
                conn.execute("DELETE FROM runs WHERE id = ?", (run_id,))

        self._privileged(delete)

    def _delete_chunk(self, run_id: str, chunk_rows: int) -> bool:
        """Delete the run's last ``chunk_rows`` samples (one transaction); True while more
        are left."""
        with self._write(f"deleting samples of run {run_id}", privileged=True) as conn:
            row = conn.execute(
                "SELECT k FROM samples WHERE run_id = ? ORDER BY k DESC LIMIT 1 OFFSET ?",
                (run_id, chunk_rows - 1),
            ).fetchone()
            first = 0 if row is None else int(row[0])
            conn.execute("DELETE FROM samples WHERE run_id = ? AND k >= ?", (run_id, first))
        return row is not None and first > 0

    def finish_deletes(self) -> list[str]:
        """Finish the deletes a crash interrupted (runs left marked deleting); their ids.

        Called when the store opens. Works on a full disk.
        """
        rows = self._conn().execute(
            "SELECT id FROM runs WHERE deleting_at IS NOT NULL ORDER BY deleting_at, rowid"
        )
        ids = [r[0] for r in rows]
        for run_id in ids:
            log.warning("finishing the delete of run %s (interrupted by a crash)", run_id)
            self._forget((run_id,))
            self._purge(run_id)
        return ids

    def _checkpoint(self) -> None:
        """Copy the WAL into the database so that the next writes reuse it (best effort)."""
        with self._write_lock, contextlib.suppress(sqlite3.Error):
            self._conn().execute("PRAGMA wal_checkpoint(PASSIVE)").fetchall()

    def mark_interrupted(self) -> list[str]:
        """Mark runs left 'queued'/'running' (by a crash) 'interrupted', keeping their data.

        Call once at server start-up, before any run starts.

        Returns:
            The ids of the runs changed, oldest first.
        """
        active = f"status IN ({_ACTIVE_SQL}) AND {_VISIBLE}"
        return self._interrupt("runs", active, RunStatus.INTERRUPTED.value, INTERRUPTED_REASON)

    def _interrupt(self, table: str, active: str, status: str, reason: str) -> list[str]:
        """Set the rows of ``table`` (runs or studies) matching ``active`` to ``status``
        with ``reason`` and an end time, in one start-up write; their ids, oldest first."""

        def mark() -> list[str]:
            with self._write(f"marking interrupted {table}", privileged=True) as conn:
                rows = conn.execute(
                    f"SELECT id FROM {table} WHERE {active} ORDER BY created_at, rowid"
                )
                ids = [r[0] for r in rows]
                if ids:
                    conn.execute(
                        f"UPDATE {table} SET status = ?, reason = ?, ended_at = ? WHERE {active}",
                        (status, reason, utc_now()),
                    )
            return ids

        ids = self._privileged(mark)
        self._forget(ids)
        return ids

    def append_samples(self, run_id: str, first_k: int, rows: np.ndarray) -> None:
        """Store rows for cycles ``first_k .. first_k + N - 1`` in one transaction.

        Args:
            run_id: The run; its columns must be set.
            first_k: Control-cycle index of the first row (>= 0).
            rows: Array of shape (N, C) with C = len(columns); stored as float64.

        Raises:
            ValueError: Not 2-D, width mismatch, columns not set, or a cycle
                index already stored (nothing is written).
            StoreFullError: The database or disk is full (nothing is written).
        """
        arr = np.ascontiguousarray(rows, dtype=_F8)
        if arr.ndim != 2:
            raise ValueError(f"rows must be 2-D (N, C); got shape {arr.shape}")
        if int(first_k) != first_k or first_k < 0:
            raise ValueError(f"first_k must be a non-negative integer; got {first_k!r}")
        n, k0 = arr.shape[0], int(first_k)
        with self._write(f"appending {n} samples to run {run_id}") as conn:
            columns = self._columns_of(conn, run_id)
            if columns is None:
                raise ValueError(f"run {run_id} has no columns; call set_columns first")
            if arr.shape[1] != len(columns):
                raise ValueError(
                    f"rows have {arr.shape[1]} columns but run {run_id} has {len(columns)}"
                )
            if n == 0:
                return
            params = ((run_id, k0 + i, arr[i].tobytes()) for i in range(n))
            try:
                conn.executemany(
                    'INSERT INTO samples (run_id, k, "values") VALUES (?, ?, ?)', params
                )
            except sqlite3.IntegrityError as exc:
                raise ValueError(
                    f"run {run_id} already has samples in k={k0}..{k0 + n - 1}"
                ) from exc
            conn.execute("UPDATE runs SET n_samples = n_samples + ? WHERE id = ?", (n, run_id))

    def _columns_of(self, conn: sqlite3.Connection, run_id: str) -> list[str] | None:
        """Return the run's columns (None if unset) without decoding its config."""
        row = conn.execute(
            f"SELECT columns_json FROM runs WHERE id = ? AND {_VISIBLE}", (run_id,)
        ).fetchone()
        if row is None:
            raise RunNotFound(f"unknown run id {run_id!r}")
        return _loads(row[0])

    def samples(
        self, run_id: str, offset: int = 0, limit: int | None = None, stride: int = 1
    ) -> tuple[list[str], np.ndarray]:
        """Return ``(columns, rows)``: rows in k order, skipping ``offset``, at most ``limit``.

        ``stride`` > 1 keeps only the rows with ``k % stride == 0`` (decimated in SQL, so a
        plot of a long run never loads all of it).

        Returns:
            The column names and a float64 array of shape (N, len(columns)).
        """
        if offset < 0 or (limit is not None and limit < 0):
            raise ValueError("offset and limit must be >= 0")
        if stride < 1:
            raise ValueError("stride must be >= 1")
        conn = self._conn()
        conn.execute("BEGIN")  # one snapshot for the columns and the rows
        try:
            cols = self._columns_of(conn, run_id) or []
            query = (
                'SELECT "values" FROM samples WHERE run_id = ? AND k % ? = 0 '
                "ORDER BY k LIMIT ? OFFSET ?"
            )
            args = (run_id, stride, -1 if limit is None else limit, offset)
            blobs = [r[0] for r in conn.execute(query, args)]
        finally:
            conn.execute("COMMIT")
        return cols, _decode_rows(blobs, len(cols))

    def iter_sample_batches(self, run_id: str, batch: int = 2000) -> Iterator[np.ndarray]:
        """Yield the run's rows in k order as float64 arrays of shape (<= batch, C).

        The id is checked now (RunNotFound before streaming starts). Each batch
        is its own short read, so a slow consumer never holds a transaction open; a run
        deleted while its batches are read raises RunNotFound at the end instead of
        ending early (an export never looks complete when it is not).
        """
        if batch <= 0:
            raise ValueError("batch must be > 0")
        width = len(self._columns_of(self._conn(), run_id) or ())
        return self._batches(run_id, width, batch)

    def _batches(self, run_id: str, width: int, batch: int) -> Iterator[np.ndarray]:
        query = 'SELECT k, "values" FROM samples WHERE run_id = ? AND k > ? ORDER BY k LIMIT ?'
        last_k = -1
        while rows := self._conn().execute(query, (run_id, last_k, batch)).fetchall():
            last_k = rows[-1][0]
            yield _decode_rows([r[1] for r in rows], width)
        visible = f"SELECT 1 FROM runs WHERE id = ? AND {_VISIBLE}"
        if self._conn().execute(visible, (run_id,)).fetchone() is None:
            raise RunNotFound(f"run {run_id} was deleted while its samples were read")

    def append_event(
        self, run_id: str, t_s: float | None, kind: str, payload: Mapping[str, Any] | None = None
    ) -> int:
        """Append an event at simulation time ``t_s`` [s]; return its per-run ``seq``."""
        if not isinstance(kind, str) or not kind:
            raise ValueError("kind must be a non-empty string")
        payload_json = _dumps(dict(payload or {}))
        t = None if t_s is None else float(t_s)
        with self._write(f"appending an event to run {run_id}") as conn:
            self._fetch_run(conn, run_id)
            seq = conn.execute(
                "SELECT COALESCE(MAX(seq) + 1, 0) FROM events WHERE run_id = ?", (run_id,)
            ).fetchone()[0]
            conn.execute(
                "INSERT INTO events (run_id, seq, t_s, wall_time, kind, payload_json)"
                " VALUES (?, ?, ?, ?, ?, ?)",
                (run_id, seq, t, utc_now(), kind, payload_json),
            )
        return int(seq)

    def events(self, run_id: str) -> list[EventRecord]:
        """Return the run's events in sequence order."""
        conn = self._conn()
        self._fetch_run(conn, run_id)
        return self._events_of(conn, run_id)

    def run_with_events(self, run_id: str) -> tuple[RunRecord, list[EventRecord]] | None:
        """The run and its events from one read snapshot (None: unknown id).

        Two queries in one transaction instead of three (``get_run`` then ``events``, which
        looks the run up again): what GET /api/runs/{id} reads.
        """
        conn = self._conn()
        conn.execute("BEGIN")
        try:
            try:
                record = self._fetch_run(conn, run_id)
            except RunNotFound:
                return None
            return record, self._events_of(conn, run_id)
        finally:
            conn.execute("COMMIT")

    @staticmethod
    def _events_of(conn: sqlite3.Connection, run_id: str) -> list[EventRecord]:
        rows = conn.execute(
            "SELECT run_id, seq, t_s, wall_time, kind, payload_json FROM events"
            " WHERE run_id = ? ORDER BY seq",
            (run_id,),
        )
        return [EventRecord(r[0], r[1], r[2], r[3], r[4], json.loads(r[5])) for r in rows]

    # --- saved presets -------------------------------------------------------------
    def save_preset(self, name: str, description: str, config: Mapping[str, Any]) -> PresetRecord:
        """Save a configuration under a new name.

        Raises:
            PresetExists: a preset with this name is saved already (nothing is written).
            StoreFullError: the database or disk is full.
        """
        now = utc_now()
        with self._write(f"saving preset {name!r}") as conn:
            try:
                conn.execute(
                    "INSERT INTO presets (name, description, config_json, created_at)"
                    " VALUES (?, ?, ?, ?)",
                    (name, description, _dumps(dict(config)), now),
                )
            except sqlite3.IntegrityError as exc:
                raise PresetExists(f"a preset named {name!r} is saved already") from exc
        return PresetRecord(name, description, dict(config), now)

    def list_presets(self) -> list[PresetRecord]:
        """The saved presets, oldest first."""
        rows = self._conn().execute(
            "SELECT name, description, config_json, created_at FROM presets"
            " ORDER BY created_at, name"
        )
        return [PresetRecord(r[0], r[1], json.loads(r[2]), r[3]) for r in rows]

    def get_preset(self, name: str) -> PresetRecord | None:
        """A saved preset by name, or None."""
        r = (
            self._conn()
            .execute(
                "SELECT name, description, config_json, created_at FROM presets WHERE name = ?",
                (name,),
            )
            .fetchone()
        )
        return None if r is None else PresetRecord(r[0], r[1], json.loads(r[2]), r[3])

    def delete_preset(self, name: str) -> bool:
        """Delete a saved preset; False if there was none of that name."""
        with self._write(f"deleting preset {name!r}", privileged=True) as conn:
            return conn.execute("DELETE FROM presets WHERE name = ?", (name,)).rowcount > 0

    # --- studies ------------------------------------------------------------------
    def create_study(
        self,
        study_id: str,
        name: str,
        spec: Mapping[str, Any],
        *,
        backend: str,
        points: Sequence[Mapping[str, Any]],
    ) -> None:
        """Store a new study (status ``queued``) with its runs' points, in run order."""
        if not _RUN_ID.fullmatch(study_id):
            raise ValueError(f"study_id must be 32 lowercase hex digits; got {study_id!r}")
        row = (study_id, name, StudyStatus.QUEUED.value, _dumps(dict(spec)), backend, len(points))
        with self._write(f"creating study {study_id}") as conn:
            conn.execute(
                "INSERT INTO studies (id, name, status, spec_json, backend, n_runs, created_at,"
                " points_json) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
                (*row, utc_now(), _dumps([dict(p) for p in points])),
            )

    def study_points(self, study_id: str) -> list[dict[str, Any]]:
        """The study's runs' points (``{"index", "point", "repeat", "seed", "params"}``).

        Raises:
            RunNotFound: unknown study id.
        """
        row = (
            self._conn()
            .execute("SELECT points_json FROM studies WHERE id = ?", (study_id,))
            .fetchone()
        )
        if row is None:
            raise RunNotFound(f"unknown study id {study_id!r}")
        points: list[dict[str, Any]] = json.loads(row[0])
        return points

    def get_study(self, study_id: str) -> StudyRecord | None:
        """The study, or None if the id is unknown."""
        row = (
            self._conn()
            .execute(f"SELECT {_STUDY_FIELDS} FROM studies WHERE id = ?", (study_id,))
            .fetchone()
        )
        return None if row is None else _row_to_study(row)

    def list_studies(self, limit: int = 100, offset: int = 0) -> list[StudyRecord]:
        """Studies, newest first."""
        if limit < 0 or offset < 0:
            raise ValueError("limit and offset must be >= 0")
        rows = self._conn().execute(
            f"SELECT {_STUDY_FIELDS} FROM studies ORDER BY created_at DESC, rowid DESC"
            " LIMIT ? OFFSET ?",
            (limit, offset),
        )
        return [_row_to_study(r) for r in rows]

    def set_study_status(
        self, study_id: str, status: StudyStatus | str, reason: str | None = None
    ) -> None:
        """Set a study's status; ``running`` sets ``started_at`` (once), a final one
        ``ended_at`` and ``reason``; ``queued``/``running`` clear the end (a resume).

        Raises:
            RunNotFound: unknown study id.
        """
        st = StudyStatus(status)
        now = utc_now()
        args: tuple[Any, ...]
        if st is StudyStatus.RUNNING:
            sets = "started_at = COALESCE(started_at, ?), ended_at = NULL, reason = NULL"
            args = (now,)
        elif st is StudyStatus.QUEUED:
            sets, args = "ended_at = NULL, reason = NULL", ()
        else:
            sets, args = "ended_at = ?, reason = ?", (now, reason)

        def write() -> None:
            with self._write(f"updating study {study_id}", privileged=True) as conn:
                cur = conn.execute(
                    f"UPDATE studies SET status = ?, {sets} WHERE id = ?",
                    (st.value, *args, study_id),
                )
                if not cur.rowcount:
                    raise RunNotFound(f"unknown study id {study_id!r}")

        self._privileged(write)
        self._forget((study_id,))  # its figures, drawn at its previous end, are stale

    def study_runs(self, study_id: str) -> list[RunRecord]:
        """The study's runs in point order (oldest first within a point)."""
        rows = self._conn().execute(
            f"SELECT {_RUN_FIELDS} FROM runs WHERE study_id = ? AND {_VISIBLE}"
            " ORDER BY json_extract(study_point_json, '$.index'), created_at, rowid",
            (study_id,),
        )
        return [_row_to_run(r) for r in rows]

    def study_counts(self, study_id: str) -> dict[str, int]:
        """``{run status: count}`` of the study's runs (statuses with none left out)."""
        rows = self._conn().execute(
            f"SELECT status, COUNT(*) FROM runs WHERE study_id = ? AND {_VISIBLE} GROUP BY status",
            (study_id,),
        )
        return {r[0]: int(r[1]) for r in rows}

    def delete_study(self, study_id: str) -> bool:
        """Delete a study and all its runs (with their samples and events); False if unknown.

        The caller makes sure none of its runs is active. Works on a full disk and is
        crash-safe like :meth:`delete_run`: one transaction deletes the study and marks its
        runs deleting, then each run is purged in chunks.
        """

        def mark() -> list[str] | None:
            with self._write(f"deleting study {study_id}", privileged=True) as conn:
                if not conn.execute("DELETE FROM studies WHERE id = ?", (study_id,)).rowcount:
                    return None
                conn.execute(
                    f"UPDATE runs SET deleting_at = ? WHERE study_id = ? AND {_VISIBLE}",
                    (utc_now(), study_id),
                )
                rows = conn.execute(
                    "SELECT id FROM runs WHERE study_id = ? ORDER BY created_at, rowid",
                    (study_id,),
                )
                return [r[0] for r in rows]

        run_ids = self._privileged(mark)
        if run_ids is None:
            return False
        self._forget((study_id, *run_ids))  # hidden from now on
        for run_id in run_ids:
            self._purge(run_id)
        if not self._degraded:
            with self._write_lock, contextlib.suppress(sqlite3.Error):
                self._conn().execute("PRAGMA incremental_vacuum").fetchall()
        return True

    def mark_studies_interrupted(self) -> list[str]:
        """Mark studies left queued/running (by a crash or a restart) ``interrupted``.

        Call once at start-up, before any study starts. Returns their ids, oldest first.
        """
        active = f"status IN ('{StudyStatus.QUEUED.value}', '{StudyStatus.RUNNING.value}')"
        status = StudyStatus.INTERRUPTED.value
        return self._interrupt("studies", active, status, STUDY_INTERRUPTED_REASON)
