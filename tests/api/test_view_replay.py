"""Replay in a real viser live view, driven per browser (raw websocket clients, no Chromium).

Two browsers replay two different stored runs at once, each posed from its own run's
stored angles at its own time, with its plot cursor there; the live arm and the run
manager are never touched; Back to live gives the browser the live arm again.
"""

from __future__ import annotations

import gc
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
import pytest

from server.store import RunStore
from server.view import LiveView, ViewSettings, create_live_view
from server.view.geoms import body_poses
from server.view.replay import ReplaySession
from tests.support.live_server import wait_for
from tests.support.stored_runs import store_run, swing_deg
from tests.support.view_fakes import FakeManager
from tests.support.viser_client import RawViserClient

TIMEOUT_S = 120.0
"""The safety timeout of the waits: only a hang reaches it, never a busy machine."""


@pytest.fixture
def setup(tmp_path: Path) -> Iterator[tuple[LiveView, FakeManager, RunStore]]:
    store = RunStore(tmp_path / "runs.sqlite3")
    manager = FakeManager()
    manager.store = store  # type: ignore[assignment]  # replays read a real store
    view = create_live_view(manager, ViewSettings(port=0))
    try:
        yield view, manager, store
    finally:
        view.close()
        manager.shutdown()
        store.close()


def browser(view: LiveView) -> tuple[RawViserClient, ReplaySession]:
    before = set(view.replay.sessions)
    client = RawViserClient(view.port)
    client.hello()
    new = wait_for(lambda: set(view.replay.sessions) - before, TIMEOUT_S, "a replay session")
    return client, view.replay.sessions[next(iter(new))]


def end_position(view: LiveView, frames: Any) -> np.ndarray:
    return np.asarray(frames.handles[view.scene.body_names.index("w2_link")].position)


def expected_end(view: LiveView, theta_deg: np.ndarray) -> np.ndarray:
    poses = body_poses(view.model, mujoco.MjData(view.model), np.radians(theta_deg))
    return poses.pos_m[view.scene.body_names.index("w2_link")]


def test_two_browsers_replay_two_runs_posed_from_their_stored_angles(
    setup: tuple[LiveView, FakeManager, RunStore],
) -> None:
    view, manager, store = setup
    run_a = store_run(store, scale=1.0)
    run_b = store_run(store, scale=-1.5, status="stopped")
    live_end = end_position(view, view.scene.frames)
    client_1, one = browser(view)
    client_2, two = browser(view)
    try:
        assert any(run_a[:8] in choice for choice in one.picker.options)
        one.start(run_a)
        two.start(run_b)
        t_s = one.run.t_s if one.run is not None else np.zeros(1)
        for who, scale, t in ((one, 1.0, 1.0), (two, -1.5, 1.0), (one, 1.0, 3.0)):
            who.seek(t)
            i = who.run.index_at(t)
            want = expected_end(view, swing_deg(t_s[[i]], scale)[0])
            wait_for(
                lambda who=who, want=want: np.allclose(
                    end_position(view, who.overlay.frames), want, atol=1e-6
                ),
                TIMEOUT_S,
                f"the replayed pose at t = {t} s",
            )
            wait_for(
                lambda who=who, i=i: who.plots.cursor_of() == pytest.approx(who.run.t_s[i]),
                TIMEOUT_S,
                "the plot cursor",
            )
        # the two replays differ from each other as their stored angles do
        a = end_position(view, one.overlay.frames)
        b = end_position(view, two.overlay.frames)
        assert np.linalg.norm(a - b) > 0.05
        assert one.slider.value == pytest.approx(3.0, abs=0.05)
        # replays never touch the live arm or the run manager
        np.testing.assert_allclose(end_position(view, view.scene.frames), live_end)
        assert manager.calls == []

        frames = one.frames_total
        one.set_speed(8.0)
        assert one.speed_box.value == "8×"
        one.toggle()
        wait_for(lambda: not one.playing, TIMEOUT_S, "the replay to reach its end")
        assert one.t_s == pytest.approx(one.run.duration_s)
        last = expected_end(view, swing_deg(one.run.t_s[[-1]], 1.0)[0])
        wait_for(
            lambda: np.allclose(end_position(view, one.overlay.frames), last, atol=1e-6),
            TIMEOUT_S,
            "the last stored pose",
        )
        assert one.frames_total > frames  # frames are drawn while it plays (how many: the
        # view loop's rate; bench/replay_fps.py measures it)
        wait_for(lambda: view.replay.renderer.rendered > 0, TIMEOUT_S, "a rendered hand image")

        one.stop()
        assert one.overlay is None and one.run is None
        assert two.run is not None  # the other browser replays on
    finally:
        client_1.close()
        client_2.close()
    wait_for(lambda: not view.replay.sessions, TIMEOUT_S, "the sessions to end with their browsers")


def test_with_a_read_token_a_locked_browser_cannot_replay_until_unlocked(
    tmp_path: Path,
) -> None:
    store = RunStore(tmp_path / "runs.sqlite3")
    manager = FakeManager()
    manager.store = store  # type: ignore[assignment]
    run_id = store_run(store)
    token = "read-me-s3cret"
    view = create_live_view(manager, ViewSettings(port=0, token=token, read_token=True))
    client, session = browser(view)
    try:
        assert session.picker.options == ("— pick a stored run —",)
        assert "Control lock" in session.status.content
        session.start(run_id)
        assert session.run is None
        assert view.access.try_unlock(session.client_id, token) == "unlocked"
        session.list_runs()
        assert any(run_id[:8] in o for o in session.picker.options)
        session.start(run_id)
        assert session.run is not None and session.run.run_id == run_id
    finally:
        client.close()
        view.close()
        manager.shutdown()
        store.close()


def test_a_stored_6_by_7_run_replays_with_its_table_plots_and_every_point(
    setup: tuple[LiveView, FakeManager, RunStore],
) -> None:
    from server.sim.config import preset

    view, _, store = setup
    run_id = store_run(store, preset("arm7_pose", {"duration_s": 2.0}), preset_name="arm7_pose")
    client, session = browser(view)
    try:
        session.start(run_id)
        session.seek(1.0)
        assert session.plots is not None
        joints = [s.title for s in session.plots.specs if s.joint]
        assert len(joints) == 7 and joints[0] == "S1 angle and its range [deg]"
        text = wait_for(
            lambda: "(6 × 7)" in session.jacobian.text and session.jacobian.text,
            TIMEOUT_S,
            "the replay's 6 × 7 table",
        )
        assert text.count("<td ") == 42 and "c2.v" in text and "W2" in text
        drawn = wait_for(
            lambda: view.replay.renderer.drawn.get(session.client_id),
            TIMEOUT_S,
            "a rendered hand image",
        )
        assert [p.name for p in drawn] == ["c0", "c1", "c2"]
        assert all(np.all(np.isfinite(p.tracked_px)) for p in drawn)
        assert all(p.desired_px is not None for p in drawn)
    finally:
        client.close()


def test_browsers_share_a_replayed_track_and_the_tracks_held_stay_within_the_budget(
    setup: tuple[LiveView, FakeManager, RunStore],
) -> None:
    """Any page can open websockets to the view: N browsers replaying must not hold N
    copies of a run's posture track, nor more tracks than the budget at once."""
    view, _, store = setup
    run_a = store_run(store, scale=1.0)
    run_b = store_run(store, scale=-1.5)
    client_1, one = browser(view)
    client_2, two = browser(view)
    client_3, three = browser(view)
    try:
        one.start(run_a)
        two.start(run_a)
        assert one.run is not None and two.run is one.run  # one track for both browsers
        held = view.replay.held_bytes()
        assert held == one.run.table.rows.nbytes + one.run.t_s.nbytes
        view.replay.budget_bytes = held + 1  # room for run_a only
        three.start(run_b)
        assert three.run is None and "too much replayed at once" in three.message
        one.stop()
        three.start(run_b)
        assert three.run is None  # the other browser still replays run_a
        two.stop()
        wait_for(lambda: gc.collect() >= 0 and view.replay.held_bytes() == 0, TIMEOUT_S, "free")
        view.replay.budget_bytes = 2 * held
        three.start(run_b)
        assert three.run is not None and three.run.run_id == run_b
        store.delete_run(run_a)
        one.start(run_a)  # a deleted run is never replayed from a shared track
        assert one.run is None
    finally:
        client_1.close()
        client_2.close()
        client_3.close()


def test_a_saved_presets_name_in_the_replay_status_is_escaped(
    setup: tuple[LiveView, FakeManager, RunStore],
) -> None:
    view, _, store = setup
    run_id = store_run(store, preset_name="my__bold__ 1.")
    client, session = browser(view)
    try:
        session.start(run_id)
        wait_for(
            lambda: r"(my\_\_bold\_\_ 1\., finished)" in session.status.content,
            TIMEOUT_S,
            "the escaped preset name",
        )
    finally:
        client.close()
