"""Figures off the request path: their own threads, a limit on renders at once, a cache.

A figure is the most expensive read (loading a run's rows and drawing up to 2400 × 2400
px). Its rows are loaded in a small thread pool of its own and it is drawn in worker
processes (matplotlib holds the GIL for most of a render: drawn in a thread it would slow
every other request of the server), so health and run control never queue behind a
figure; at most ``max_renders`` are loaded or drawn at once, at most ``max_waiting`` more
wait for their turn (on the event loop: no thread each), and a further request gets 429
at once (no queue to pile up). Figures of ended runs never change: they are cached
(LRU within a byte budget) under the run ids, kind and size, and dropped when the store
forgets one of their runs (deleted, ended) or their study (`server.store.ForgetHook`).
"""

from __future__ import annotations

import asyncio
import multiprocessing
import threading
from collections import OrderedDict
from collections.abc import Callable, Hashable
from concurrent.futures import Executor, ProcessPoolExecutor, ThreadPoolExecutor
from typing import TypeVar

from fastapi import HTTPException, status

__all__ = ["FigureCache", "FigureService"]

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


class FigureService:
    """Renders figures in ``max_renders`` threads of its own; 429 beyond that.

    Args:
        max_renders: figures rendered at once [-].
        cache_bytes: budget of the cache of ended runs' figures [bytes].
        max_waiting: requests that wait for a render slot (e.g. a page's three figures)
            before further ones get 429 [-].
        processes: draw in worker processes (False: in the figure threads).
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

    def _drawer(self) -> Executor:
        if not self._processes:
            return self._pool
        with self._draw_lock:
            if self._draw_pool is None:  # spawned: the server has threads, never fork it
                context = multiprocessing.get_context("spawn")
                self._draw_pool = ProcessPoolExecutor(self.max_renders, mp_context=context)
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
