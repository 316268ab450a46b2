"""The figure service: renders beyond its limit get 429 at once; its caches' bounds and drops."""

from __future__ import annotations

import asyncio
import threading
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from fastapi import HTTPException

from server.api.figure_service import FigureCache, FigureRowsCache, FigureService
from server.figure_rows import FigureRows


def test_renders_beyond_the_limit_and_its_waiting_room_are_refused_at_once() -> None:
    service = FigureService(max_renders=2, cache_bytes=0, max_waiting=1)
    gate = threading.Event()
    started = threading.Semaphore(0)

    def slow() -> bytes:
        started.release()
        gate.wait(30)
        return b"png"

    async def scenario() -> tuple[list[bytes], int]:
        running = [asyncio.ensure_future(service.run(slow)) for _ in range(2)]
        for _ in range(2):  # both hold a slot
            await asyncio.get_running_loop().run_in_executor(None, started.acquire)
        waiting = asyncio.ensure_future(service.run(lambda: b"waited"))  # the waiting room
        await asyncio.sleep(0)
        with pytest.raises(HTTPException) as info:
            await service.run(lambda: b"never")
        gate.set()
        done = [*await asyncio.gather(*running), await waiting]
        return done, info.value.status_code

    try:
        done, code = asyncio.run(scenario())
    finally:
        gate.set()
        service.close()
    assert code == 429
    assert done == [b"png", b"png", b"waited"]


def test_the_cache_keeps_its_budget_and_drops_a_deleted_run() -> None:
    cache = FigureCache(max_bytes=10)
    cache.put(("a",), b"12345", frozenset({"r1"}))
    cache.put(("b",), b"12345", frozenset({"r1", "r2"}))
    assert cache.get(("a",)) == b"12345"
    cache.put(("c",), b"123", frozenset({"r3"}))  # over budget: the least recent goes
    assert cache.get(("b",)) is None
    assert cache.size_bytes <= 10
    cache.put(("big",), b"x" * 11, frozenset({"r4"}))  # alone over budget: not kept
    assert cache.get(("big",)) is None
    cache.drop_run("r1")
    assert cache.get(("a",)) is None
    assert cache.get(("c",)) == b"123"


def _rows(n: int, width: int = 4) -> FigureRows:
    return FigureRows([f"c{i}" for i in range(width)], np.zeros((n, width)), n)


def test_the_rows_cache_reads_an_ended_run_once_and_a_running_one_every_time() -> None:
    rows = FigureRowsCache(max_entries=4, max_bytes=10_000)
    reads: list[str] = []

    def read(run_id: str) -> FigureRows:
        reads.append(run_id)
        return _rows(10)

    first = rows.load("r1", "v1", lambda: read("r1"), ended=True, since=rows.mark())
    again = rows.load("r1", "v1", lambda: read("r1"), ended=True, since=rows.mark())
    assert again is first and reads == ["r1"] and "r1" in rows
    with pytest.raises(ValueError):
        first.rows[0, 0] = 1.0  # shared by requests: read-only
    rows.load("r1", "v2", lambda: read("r1"), ended=True, since=rows.mark())  # a new record
    assert reads == ["r1", "r1"]
    for _ in range(2):  # still running: read each time, never kept
        rows.load("r2", "v1", lambda: read("r2"), ended=False, since=rows.mark())
    assert reads == ["r1", "r1", "r2", "r2"] and "r2" not in rows


def test_the_rows_cache_keeps_its_bounds() -> None:
    rows = FigureRowsCache(max_entries=2, max_bytes=1000)  # 10 rows × 4 columns: 320 B
    for run_id in ("a", "b", "c"):
        rows.load(run_id, 0, lambda: _rows(10), ended=True, since=rows.mark())
    assert len(rows) == 2 and "a" not in rows and rows.size_bytes == 640
    rows.load("d", 0, lambda: _rows(20), ended=True, since=rows.mark())  # 640 B: over budget
    assert "b" not in rows and "c" in rows and "d" in rows and rows.size_bytes == 960
    rows.load("big", 0, lambda: _rows(40), ended=True, since=rows.mark())  # alone over
    assert "big" not in rows and "d" in rows
    rows.drop_run("c")
    rows.drop_run("d")
    assert len(rows) == 0 and rows.size_bytes == 0


def test_rows_read_while_their_run_was_forgotten_are_not_kept() -> None:
    # the mark is taken before the run's record is read; a delete (or end) that the store
    # announces after it, while the rows are read, must not leave them kept
    rows = FigureRowsCache()
    since = rows.mark()

    def deleted_meanwhile() -> FigureRows:
        rows.drop_run("r1")
        return _rows(10)

    rows.load("r1", "v1", deleted_meanwhile, ended=True, since=since)
    assert "r1" not in rows
    rows.drop_run("other")  # another run's forget does not stop this one being kept
    rows.load("r1", "v1", lambda: _rows(10), ended=True, since=since + 1)
    assert "r1" in rows


def test_requests_for_a_run_being_read_wait_for_that_read() -> None:
    rows = FigureRowsCache()
    reading, gate = threading.Event(), threading.Event()
    reads: list[int] = []

    def slow() -> FigureRows:
        reads.append(1)
        reading.set()
        assert gate.wait(30)
        return _rows(10)

    with ThreadPoolExecutor(3) as pool:
        first = pool.submit(rows.load, "r1", "v1", slow, ended=True, since=0)
        assert reading.wait(30)
        others = [pool.submit(rows.load, "r1", "v1", slow, ended=True, since=0) for _ in range(2)]
        gate.set()
        found = [first.result(30), *(f.result(30) for f in others)]
    assert reads == [1] and all(f is found[0] for f in found)
    assert rows.hits == 2 and rows.misses == 1


def test_the_service_forgets_a_run_in_both_caches() -> None:
    service = FigureService(1, 1000, processes=False)
    try:
        service.cache.put(("run", "joints", "r1"), b"png", frozenset({"r1"}))
        service.rows.load("r1", "v1", lambda: _rows(3), ended=True, since=0)
        service.forget("r1")
        assert "r1" not in service.cache and "r1" not in service.rows
    finally:
        service.close()
