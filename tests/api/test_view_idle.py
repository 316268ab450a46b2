"""With no browser connected the live view draws nothing; one that connects gets it all.

Counted in calls (never in time): posing the scene, annotating the hand image, refreshing
the plots and the Ĵ table. The history and the control panel follow the run all along,
so a browser that connects later gets the live run's pose, image, plots and table at once.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest

import server.view.view as view_module
from server.view import LiveView
from server.view.jacobian import EMPTY
from tests.support.live_server import wait_for
from tests.support.view_fakes import FakeManager, fake_live_view, pose_drawn, quick_config
from tests.support.viser_client import watcher

Counted = tuple[LiveView, FakeManager, Counter[str], Counter[str]]
"""The view, its manager, the drawing calls made so far and the view thread's ticks
(``ticks["done"]``: ticks ended)."""


@pytest.fixture
def counted(monkeypatch: pytest.MonkeyPatch) -> Iterator[Counted]:
    with fake_live_view() as (view, manager):
        calls: Counter[str] = Counter()
        ticks: Counter[str] = Counter()

        def counting(name: str, fn: Callable[..., Any]) -> Callable[..., Any]:
            def wrapper(*args: Any, **kwargs: Any) -> Any:
                out = fn(*args, **kwargs)
                calls[name] += 1  # once it is done: what it drew is there to look at
                return out

            return wrapper

        def tick(now: float) -> None:
            try:
                tick_of_the_view(now)
            finally:
                ticks["done"] += 1

        tick_of_the_view = view._tick
        monkeypatch.setattr(view, "_tick", tick)  # the thread looks it up every tick

        monkeypatch.setattr(view_module, "annotate", counting("annotate", view_module.annotate))
        monkeypatch.setattr(view_module, "body_poses", counting("poses", view_module.body_poses))
        monkeypatch.setattr(view.scene, "set_poses", counting("set_poses", view.scene.set_poses))
        monkeypatch.setattr(
            view.scene, "set_camera_image", counting("frustum", view.scene.set_camera_image)
        )
        monkeypatch.setattr(view.plots, "update", counting("plots", view.plots.update))
        monkeypatch.setattr(view.jacobian, "show", counting("table", view.jacobian.show))
        yield view, manager, calls, ticks


def later_ticks(ticks: Counter[str], n: int) -> None:
    """Wait for ``n`` ticks of the view thread that start after this call (the one under
    way, if any, is not counted)."""
    seen = ticks["done"]
    wait_for(lambda: ticks["done"] > seen + n, what=f"{n} more ticks of the view")


def test_without_a_browser_nothing_is_drawn_and_one_that_connects_gets_it_all(
    counted: Counted,
) -> None:
    view, manager, calls, ticks = counted
    assert not view.server.get_clients()
    run_id = manager.submit(quick_config(), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: manager.image_snapshot(run_id) is not None, what="a hand image")
    # the view thread follows the run (its history fills) but draws none of it
    wait_for(lambda: len(view.history) > 30, what="thirty plotted cycles")
    wait_for(lambda: view.snapshot_rate.rate_hz(time.monotonic()) > 0, what="snapshots counted")
    assert sum(calls.values()) == 0, calls
    assert view.image_points == [] and view.jacobian.text == EMPTY
    t, *series = view.plots._handles[0][0].data  # as made: one point with no value
    assert len(t) == 1 and np.isnan(np.concatenate(series)).all()

    client = watcher(view.server)  # a browser connects while the run goes on
    try:
        wait_for(lambda: calls["annotate"] and calls["plots"] and calls["set_poses"], what="drawn")
        assert calls["frustum"] >= 1 and calls["table"] >= 1
        assert view.image_points, "the hand image's points"
        assert view.jacobian.text != EMPTY
        t, *series = view.plots._handles[0][0].data
        assert len(t) > 30 and all(len(s) == len(t) for s in series)  # the history so far
        manager.pause(run_id)
        wait_for(lambda: view.state.status == "paused", what="paused")
        snap = manager.snapshot(run_id)
        assert snap is not None
        wait_for(lambda: pose_drawn(view, snap.qpos), what="the current pose drawn")
        # a paused run sends no new snapshot: the same pose is not posed again (the tick
        # that found it may still be posing it: counted from the next one on)
        wait_for(lambda: view.state.snapshot is snap, what="the paused snapshot followed")
        later_ticks(ticks, 1)
        posed = calls["poses"]
        later_ticks(ticks, 20)
        assert view.state.snapshot is snap and calls["poses"] == posed
    finally:
        client.close()
    wait_for(lambda: not view.server.get_clients(), what="the client gone")
    manager.resume(run_id)
    wait_for(lambda: view.state.status == "running", what="running again")
    before = view.history.appended
    wait_for(lambda: view.history.appended > before + 10, what="ten more cycles")
    drawn = dict(calls)
    wait_for(lambda: view.history.appended > before + 20, what="ten more cycles")
    assert dict(calls) == drawn  # gone again: nothing drawn
