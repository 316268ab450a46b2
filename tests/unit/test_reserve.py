"""The disk reserve: made in parts, released one part at a time, the last parts kept."""

from __future__ import annotations

from pathlib import Path

import pytest

from server.reserve import SpaceReserve, format_bytes
from server.store import RunStore, StoreFullError


def test_parts_are_made_and_released_one_at_a_time(tmp_path: Path) -> None:
    reserve = SpaceReserve(tmp_path / "db.reserve", 40_000, parts=4)
    assert not reserve.held and reserve.make() and reserve.held
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"db.reserve.{i}" for i in range(4)]
    assert all(p.stat().st_size == 10_000 for p in tmp_path.iterdir())
    assert reserve.release() and reserve.held_parts() == 3 and not reserve.held
    assert reserve.release(keep=2) and reserve.held_parts() == 2
    assert not reserve.release(keep=2)  # the last two stay for deletes
    assert reserve.release() and reserve.release() and not reserve.release()
    assert reserve.make() and reserve.held
    assert format_bytes(1_600_000) == "1.6 MB" and format_bytes(12) == "12 B"


def test_a_degraded_store_refuses_new_data_saying_what_it_needs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    store = RunStore(tmp_path / "runs.sqlite3", reserve_bytes=40_000)
    run_id = store.create_run({"a": 1})
    store.reserve.release()
    store._degraded = True  # as after a full disk
    monkeypatch.setattr(SpaceReserve, "free_bytes", lambda self: 1000)
    with pytest.raises(StoreFullError) as info:
        store.create_run({"a": 2})
    assert info.value.free_bytes == 1000 and info.value.needed_bytes == 80_000
    assert "needs 80.0 kB free" in str(info.value) and "delete runs" in str(info.value)
    assert store.delete_run(run_id)  # deletes still run
    monkeypatch.setattr(SpaceReserve, "free_bytes", lambda self: 10**9)  # room again
    assert store.create_run({"a": 3})
    assert not store.degraded and store.reserve.held
    store.close()
