"""Figures off the request path: their own threads, a limit on renders at once, a cache.

A figure is the most expensive read (loading a run's rows and drawing up to 2400 × 2400
px). Its rows are loaded in a small thread pool of its own and it is drawn in worker
processes (matplotlib holds the GIL for most of a render: drawn in a thread it would slow
every other request of the server; they end with the server, even a killed one:
`exit_with_parent`), so health and run control never queue behind a figure; at most
``max_renders`` are loaded or drawn at once, at most ``max_waiting`` more wait for their
turn (on the event loop: no thread each), and a further request gets 429 at once (no
queue to pile up). Figures of ended runs never change: they are cached
(LRU within a byte budget) under the run ids, kind and size, and dropped when the store
forgets one of their runs (deleted, ended) or their study (`server.store.ForgetHook`).
So are an ended run's rows as reduced for its figures (:class:`FigureRowsCache`): a run
page's four figures (each a kind or size of its own) read and reduce the run once.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
import threading
import time
from collections import OrderedDict
from collections.abc import Callable, Hashable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from typing import TypeVar

import numpy as np
from fastapi import HTTPException, status

from server.api.forget_log import ForgetLog
from server.figure_rows import FigureRows

__all__ = [
    "ROWS_CACHE_BYTES",
    "ROWS_CACHE_ENTRIES",
    "FigureCache",
    "FigureRowsCache",
    "FigureService",
]

T = TypeVar("T")
L = TypeVar("L")
FigureKey = tuple[Hashable, ...]
"""(kind, run ids…, width, height, …): what a figure depends on besides its runs' data."""


class FigureCache:
    """Finished runs' PNGs by key, least recently used out first, within ``max_bytes``."""

    def __init__(self, max_bytes: int) -> None:
        self.max_bytes = max(0, int(max_bytes))
        self._items: OrderedDict[FigureKey, tuple[bytes, frozenset[str]]] = OrderedDict()
        self._bytes = 0
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, key: FigureKey) -> bytes | None:
        """The cached PNG, or None."""
        with self._lock:
            item = self._items.get(key)
            if item is None:
                self.misses += 1
                return None
            self._items.move_to_end(key)
            self.hits += 1
            return item[0]

    def put(self, key: FigureKey, png: bytes, run_ids: frozenset[str]) -> None:
        """Keep ``png`` (of the runs ``run_ids``) unless it alone exceeds the budget."""
        if len(png) > self.max_bytes:
            return
        with self._lock:
            old = self._items.pop(key, None)
            if old is not None:
                self._bytes -= len(old[0])
            self._items[key] = (png, run_ids)
            self._bytes += len(png)
            while self._bytes > self.max_bytes and self._items:
                _, (dropped, _) = self._items.popitem(last=False)
                self._bytes -= len(dropped)

    def drop_run(self, run_id: str) -> None:
        """Forget every figure that shows ``run_id``: a run's or study's id (the store's
        forget hook: it was deleted or changed)."""
        with self._lock:
            for key in [k for k, (_, ids) in self._items.items() if run_id in ids]:
                png, _ = self._items.pop(key)
                self._bytes -= len(png)

    def __contains__(self, run_id: object) -> bool:
        """Whether a cached figure shows ``run_id`` (a run or study id)."""
        with self._lock:
            return any(run_id in ids for _, ids in self._items.values())

    @property
    def size_bytes(self) -> int:
        """Bytes held now."""
        return self._bytes


ROWS_CACHE_ENTRIES = 8
"""Ended runs whose figure rows are kept (a page's one run, a comparison's up to 8) [-]."""

ROWS_CACHE_BYTES = 50_000_000
"""Budget of the kept figure rows [bytes]: a run's reduced rows are at most
:data:`server.figure_rows.MAX_FIGURE_ROWS` (4000) × its columns float64, e.g. 5.7 MB at
177 columns (6 × 7) plus 0.4 MB of exact sums, 0.1 MB at 32 columns (1 × 2)."""


def _rows_bytes(found: FigureRows) -> int:
    """Bytes of the arrays ``found`` holds."""
    totals = found.totals
    extra = 0
    if totals is not None:
        extra = totals.abs_cumsum.nbytes + totals.sum_sq.nbytes + totals.n_finite.nbytes
    return int(found.rows.nbytes) + extra


def _frozen(found: FigureRows) -> FigureRows:
    """``found`` with its arrays read-only: shared by requests, never changed."""
    arrays = [found.rows]
    if found.totals is not None:
        arrays += [found.totals.abs_cumsum, found.totals.sum_sq, found.totals.n_finite]
    for array in arrays:
        if isinstance(array, np.ndarray):
            array.setflags(write=False)
    return found


class FigureRowsCache:
    """Ended runs' figure rows (:class:`~server.figure_rows.FigureRows`) by run id, least
    recently used out first, at most ``max_entries`` of them within ``max_bytes``.

    An entry holds the ``version`` of the record it was read for (the run's ``ended_at``
    and stored rows) and is used only for a record with the same. A run that is still
    queued or running is read anew on every request (its rows grow) and never kept. The
    store's forget hook (:meth:`drop_run`) removes a run's entry when it is deleted or
    ends; rows read from a record taken before the run was forgotten are not kept
    (:meth:`mark` before the record is read, then ``load(..., since=mark)``). Requests
    for a run being read wait for that read instead of reading the run again. The rows
    are shared between requests: their arrays are made read-only.
    """

    def __init__(
        self,
        max_entries: int = ROWS_CACHE_ENTRIES,
        max_bytes: int = ROWS_CACHE_BYTES,
        forgotten: int = 4096,
    ) -> None:
        self.max_entries = max(0, int(max_entries))
        self.max_bytes = max(0, int(max_bytes))
        self._lock = threading.Lock()
        self._items: OrderedDict[str, tuple[Hashable, FigureRows, int]] = OrderedDict()
        self._bytes = 0
        self._reading: dict[str, tuple[threading.Lock, list[int]]] = {}  # run id -> (lock, users)
        self._forgotten = ForgetLog(forgotten)
        self.hits = 0
        self.misses = 0

    def mark(self) -> int:
        """The drops so far: take it before reading the record whose rows :meth:`load` reads."""
        with self._lock:
            return self._forgotten.count

    def _hit(self, run_id: str, version: Hashable) -> FigureRows | None:
        item = self._items.get(run_id)  # under self._lock
        if item is None or item[0] != version:
            return None
        self._items.move_to_end(run_id)
        self.hits += 1
        return item[1]

    def load(
        self,
        run_id: str,
        version: Hashable,
        read: Callable[[], FigureRows],
        *,
        ended: bool,
        since: int,
    ) -> FigureRows:
        """Run ``run_id``'s figure rows: kept ones of the same ``version``, else ``read()``
        (kept when ``ended`` and the run was not forgotten after ``since``)."""
        if not ended:
            return read()
        with self._lock:
            hit = self._hit(run_id, version)
            if hit is not None:
                return hit
            gate = self._reading.setdefault(run_id, (threading.Lock(), [0]))
            gate[1][0] += 1
        try:
            with gate[0]:  # one read of a run at a time: the others wait and find it kept
                with self._lock:
                    hit = self._hit(run_id, version)
                    if hit is None:
                        self.misses += 1
                if hit is not None:
                    return hit
                found = _frozen(read())
                self._put(run_id, version, found, since)
                return found
        finally:
            with self._lock:
                gate[1][0] -= 1
                if not gate[1][0]:
                    del self._reading[run_id]

    def _put(self, run_id: str, version: Hashable, found: FigureRows, since: int) -> None:
        size = _rows_bytes(found)
        with self._lock:
            if self._forgotten.since(run_id, since):
                return  # forgotten since its record was read: not kept
            if size > self.max_bytes or not self.max_entries:
                return
            old = self._items.pop(run_id, None)
            if old is not None:
                self._bytes -= old[2]
            self._items[run_id] = (version, found, size)
            self._bytes += size
            while self._items and (
                self._bytes > self.max_bytes or len(self._items) > self.max_entries
            ):
                _, (_, _, dropped) = self._items.popitem(last=False)
                self._bytes -= dropped

    def drop_run(self, run_id: str) -> None:
        """Forget run ``run_id``'s rows (the store's forget hook: deleted, or ended)."""
        with self._lock:
            old = self._items.pop(run_id, None)
            if old is not None:
                self._bytes -= old[2]
            self._forgotten.record(run_id)

    def __contains__(self, run_id: object) -> bool:
        """Whether rows of run ``run_id`` are kept."""
        with self._lock:
            return run_id in self._items

    def __len__(self) -> int:
        with self._lock:
            return len(self._items)

    @property
    def size_bytes(self) -> int:
        """Bytes held now."""
        return self._bytes


PARENT_POLL_S = 1.0
"""How often a drawing process checks that the server that started it is still there [s]."""


def exit_with_parent(parent_pid: int) -> None:
    """In a drawing process: end it as soon as the server process ``parent_pid`` is gone.

    A server that is killed (SIGKILL, the OOM killer) never shuts its pool down, and the
    pool's processes would wait for work forever (each holds a copy of its inherited call
    queue's writing end, so they never see it close): ~160 MB each, left behind by every
    killed server.
    """

    def watch() -> None:
        while os.getppid() == parent_pid:
            time.sleep(PARENT_POLL_S)
        os._exit(0)

    threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()


class FigureService:
    """Renders figures in ``max_renders`` threads of its own; 429 beyond that.

    Args:
        max_renders: figures rendered at once [-].
        cache_bytes: budget of the cache of ended runs' figures [bytes].
        max_waiting: requests that wait for a render slot (e.g. a page's three figures)
            before further ones get 429 [-].
        processes: draw in worker processes (False: in the figure threads).

    Attributes:
        cache: ended runs' and studies' PNGs (:class:`FigureCache`).
        rows: ended runs' figure rows (:class:`FigureRowsCache`, its default bounds).
    """

    def __init__(
        self,
        max_renders: int,
        cache_bytes: int,
        *,
        max_waiting: int = 8,
        processes: bool = True,
    ) -> None:
        self.max_renders = max_renders
        self.max_waiting = max_waiting
        self._admitted = 0  # rendering or waiting; touched on the event loop only
        self._turns: asyncio.Semaphore | None = None
        self._pool = ThreadPoolExecutor(max_renders, thread_name_prefix="figure")
        self._processes = processes
        self._draw_pool: ProcessPoolExecutor | None = None
        self._draw_lock = threading.Lock()
        self.cache = FigureCache(cache_bytes)
        self.rows = FigureRowsCache()

    def forget(self, run_id: str) -> None:
        """Drop what both caches keep of a run or study (the store's forget hook)."""
        self.cache.drop_run(run_id)
        self.rows.drop_run(run_id)

    def _drawer(self) -> Executor:
        if not self._processes:
            return self._pool
        with self._draw_lock:
            if self._draw_pool is None:  # spawned: the server has threads, never fork it
                context = multiprocessing.get_context("spawn")
                self._draw_pool = ProcessPoolExecutor(
                    self.max_renders,
                    mp_context=context,
                    initializer=exit_with_parent,
                    initargs=(os.getpid(),),
                )
            return self._draw_pool

    async def _enter(self) -> None:
        """Wait for a render slot, or HTTP 429 when the slots and the waiting room are full."""
        if self._admitted >= self.max_renders + self.max_waiting:
            raise HTTPException(
                status.HTTP_429_TOO_MANY_REQUESTS,
                detail=f"{self.max_renders} figures are being rendered and "
                f"{self.max_waiting} wait; retry in a moment",
                headers={"Retry-After": "2"},
            )
        if self._turns is None:
            self._turns = asyncio.Semaphore(self.max_renders)
        self._admitted += 1
        try:
            await self._turns.acquire()
        except BaseException:
            self._admitted -= 1
            raise

    def _leave(self) -> None:
        assert self._turns is not None
        self._turns.release()
        self._admitted -= 1

    async def run(self, build: Callable[[], T]) -> T:
        """``build()`` in the figure threads once a slot is free (429 when too many wait)."""
        await self._enter()
        try:
            return await asyncio.get_running_loop().run_in_executor(self._pool, build)
        finally:
            self._leave()

    async def render(self, load: Callable[[], L], draw: Callable[[L], bytes]) -> bytes:
        """``draw(load())``: ``load`` in a figure thread, ``draw`` (picklable, like its
        argument) in a figure process, once a slot is free (429 when too many wait)."""
        await self._enter()
        loop = asyncio.get_running_loop()
        try:
            data = await loop.run_in_executor(self._pool, load)
            return await loop.run_in_executor(self._drawer(), draw, data)
        finally:
            self._leave()

    def close(self) -> None:
        """Stop the figure threads and processes (waits for renders under way)."""
        self._pool.shutdown(wait=True, cancel_futures=True)
        with self._draw_lock:
            if self._draw_pool is not None:
                self._draw_pool.shutdown(wait=True, cancel_futures=True)
                self._draw_pool = None
