"""The figure service: renders beyond its limit get 429 at once; the cache's budget and drops."""

from __future__ import annotations

import asyncio
import threading

import pytest
from fastapi import HTTPException

from server.api.figure_service import FigureCache, FigureService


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
