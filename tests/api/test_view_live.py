"""The live view on a running ServoRun: port pinning, following the run, controls → events."""

from __future__ import annotations

import contextlib
import dataclasses
import socket
import time
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import viser

from server.sim.config import PRESETS, preset
from server.sim.types import Snapshot
from server.view import LiveView, ViewError, ViewPortInUse, ViewSettings, create_live_view
from server.view.fields import ALPHA_LOG_OFF, slider_to_alpha
from server.view.gui import ControlPanel
from server.view.images import placeholder_image
from server.view.runs import RunCatalog, RunState, button_states
from server.view.server import port_is_free, start_viser
from server.view.view import RateMeter
from tests.support.live_server import wait_for
from tests.support.view_fakes import FakeManager, pose_drawn, quick_config
from tests.support.viser_client import watcher


def user_sets(handle: Any, value: Any) -> None:
    """What a browser does: change the value, then the callbacks run with a client id."""
    handle._impl.value = value
    for cb in list(handle._impl.update_cb):
        cb(viser.GuiEvent(client=None, client_id=7, target=handle))


@contextlib.contextmanager
def at_once(view: LiveView) -> Iterator[None]:
    """Changes typed in the block reach the view thread together, as one change: it
    cannot flush between them (a loaded machine could stall the test between two past
    the panel's debounce, and two changes would be sent)."""
    with view.panel._lock:
        yield


def user_clicks(button: Any) -> None:
    for cb in list(button._impl.update_cb):
        cb(viser.GuiEvent(client=None, client_id=7, target=button))


@contextlib.contextmanager
def panel_on_a_run(m: FakeManager) -> Iterator[tuple[ControlPanel, str, Snapshot]]:
    """A control panel on a viser server of its own, synced to a running projection run
    of ``m``: ``(panel, run_id, the run's first snapshot)``; the server stops after."""
    server = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        panel = ControlPanel(server.gui, m, RunCatalog(m))
        run_id = m.submit(quick_config(feature_source="projection"))
        snap = wait_for(lambda: m.snapshot(run_id), what="a snapshot")
        panel.sync(RunState(run_id, "running", snap))
        yield panel, run_id, snap
    finally:
        server.stop()


@pytest.fixture
def manager() -> Iterator[FakeManager]:
    m = FakeManager()
    yield m
    m.shutdown()


@pytest.fixture
def view(manager: FakeManager) -> Iterator[LiveView]:
    """A view with one connected client (without any it draws nothing)."""
    v = create_live_view(manager, ViewSettings(port=0))
    client = watcher(v.server)
    yield v
    client.close()
    v.close()


def set_events(manager: FakeManager, run_id: str) -> list[dict[str, Any]]:
    return [e.payload for e in manager.events[run_id] if e.kind == "set"]


def patches(manager: FakeManager) -> list[Any]:
    """The live changes the panel sent to the manager, in order."""
    return [changes for kind, changes in manager.calls if kind == "patch"]


def flushed(view: LiveView) -> bool:
    """True once the view thread has dealt with every change typed so far (sent or not)."""
    return not view.panel._pending


# --- the server ---------------------------------------------------------------------
def test_a_taken_port_fails_clearly_and_never_drifts(manager: FakeManager) -> None:
    with socket.socket() as holder:
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        port = holder.getsockname()[1]
        assert not port_is_free("127.0.0.1", port)
        with pytest.raises(ViewPortInUse, match=f"port {port} on 127.0.0.1 is already in use"):
            start_viser("127.0.0.1", port)
        with pytest.raises(ViewPortInUse, match=str(port)):
            LiveView(manager, ViewSettings(port=port))


def ports_to_ask_for() -> Iterator[int]:
    """Loopback ports free when probed, one after another: another process (an xdist
    worker's server or client) may take one between the probe and the test's bind, and
    then the test asks for the next."""
    for _ in range(5):
        with socket.socket() as probe:
            probe.bind(("127.0.0.1", 0))
            port = int(probe.getsockname()[1])
        yield port
    pytest.fail("every port probed free was taken before the view could bind it")


def test_the_view_listens_on_exactly_the_requested_port(manager: FakeManager) -> None:
    for port in ports_to_ask_for():
        try:
            v = LiveView(manager, ViewSettings(port=port))
        except ViewPortInUse:
            continue  # taken since the probe, by another process
        break
    try:
        assert v.port == port and v.url == f"http://127.0.0.1:{port}"
        assert not port_is_free("127.0.0.1", port)
    finally:
        v.close()
        v.close()  # idempotent
    assert wait_for(lambda: port_is_free("127.0.0.1", port), 120.0, "the port to be released")


def test_a_non_loopback_host_is_refused_without_explicit_permission(manager: FakeManager) -> None:
    with pytest.raises(ViewError, match="without a token"):
        LiveView(manager, ViewSettings(host="0.0.0.0", port=0))


def test_settings_are_read_from_the_app_settings() -> None:
    class AppSettings:
        view_host = "127.0.0.1"
        view_port = 8123
        allow_remote_without_token = False

    class OtherNames:
        viser_host = "localhost"
        viser_port = 0

    assert ViewSettings.from_settings(AppSettings()) == ViewSettings(port=8123)
    assert ViewSettings.from_settings(OtherNames()) == ViewSettings(host="localhost", port=0)


def test_rate_meter() -> None:
    meter = RateMeter(window_s=2.0)
    for i in range(60):
        meter.tick(i / 30)
    assert meter.rate_hz(2.0) == pytest.approx(30.0, abs=0.5)
    assert meter.rate_hz(10.0) == 0.0


def test_button_states() -> None:
    assert button_states("none") == dict(
        start=True, pause=False, resume=False, stop=False, reset=True
    )
    assert button_states("running")["pause"] and not button_states("running")["start"]
    assert button_states("paused")["resume"] and button_states("paused")["stop"]
    assert button_states("finished")["start"]


# --- following a run ------------------------------------------------------------------
def test_the_view_follows_the_live_run_and_draws_its_poses(
    manager: FakeManager, view: LiveView
) -> None:
    run_id = manager.submit(quick_config(), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: view.image_rate.rate_hz(time.monotonic()) > 0, what="an image")
    assert view.state.run_id == run_id and view.state.preset == "case3"
    wait_for(lambda: len(view.history) > 10, what="ten plotted cycles")
    manager.pause(run_id)
    wait_for(lambda: view.state.status == "paused", what="paused")
    snap = manager.snapshot(run_id)
    assert snap is not None
    # the view thread draws at its own rate
    wait_for(lambda: pose_drawn(view, snap.qpos), what="the paused pose drawn")
    assert view.plots.layout is not None
    wait_for(  # the panel follows at the GUI rate
        lambda: view.panel.pause.disabled and not view.panel.resume.disabled, what="Resume"
    )
    manager.resume(run_id)
    wait_for(lambda: view.state.status == "running", what="running again")
    manager.stop(run_id)
    wait_for(lambda: view.state.status == "stopped", what="stopped")
    wait_for(lambda: not view.panel.start.disabled, what="Start enabled")


def test_a_run_without_images_never_shows_the_last_runs_picture(
    manager: FakeManager, view: LiveView
) -> None:
    first = manager.submit(quick_config(), preset="case3")  # vision: rendered images
    wait_for(lambda: view.image_rate.rate_hz(time.monotonic()) > 0, what="an image")
    manager.stop(first)
    wait_for(lambda: view.state.status == "stopped", what="stopped")
    second = manager.submit(quick_config(feature_source="projection"), preset="case3")
    wait_for(lambda: view.state.run_id == second, what="the projection run followed")
    # the projection source renders nothing: the panel says so, not the vision run's image
    wanted = placeholder_image(320, 240, "projection: no image")
    wait_for(lambda: np.array_equal(view.image.image, wanted), what="the placeholder")
    manager.stop(second)


@pytest.mark.parametrize(("name", "points"), [("case3", 1), ("arm7_pose", 3)])
def test_the_scene_draws_a_ray_to_every_tracked_point(
    manager: FakeManager, view: LiveView, name: str, points: int
) -> None:
    """CASE 3 (1 × 2) tracks one point; arm7_pose (6 × 7) three marker corners."""
    config = preset(name, {"pace": "realtime", "duration_s": 600.0, "feature_source": "projection"})
    run_id = manager.submit(config, preset=name)
    wait_for(lambda: view.state.status == "running", what="running")
    snap = wait_for(lambda: manager.snapshot(run_id), what="a snapshot")
    assert len(snap.points) == points
    rays = view.scene.marks.rays
    wait_for(
        lambda: rays["tracked"].count == points and rays["desired"].count == points,
        what=f"{points} ray(s) to the tracked and to the desired points",
    )
    assert rays["tracked"].ends.points.shape == (points, 3)
    manager.stop(run_id)


def test_gui_gain_change_is_a_patch_recorded_as_one_event(
    manager: FakeManager, view: LiveView
) -> None:
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    user_sets(view.panel.gain_slider, 0.12)
    wait_for(lambda: set_events(manager, run_id), what="the set event")
    wait_for(lambda: flushed(view), what="the change dealt with")
    assert patches(manager) == [{"gain": 0.12}]
    assert set_events(manager, run_id) == [{"gain": 0.12}]
    wait_for(lambda: (s := manager.snapshot(run_id)) is not None and s.gain == 0.12)


class PanelClock:
    """``time`` for the panel module, moved on by the test."""

    def __init__(self) -> None:
        self.now = 100.0

    def monotonic(self) -> float:
        return self.now


def test_a_drag_is_debounced_into_one_change(
    monkeypatch: pytest.MonkeyPatch, manager: FakeManager
) -> None:
    """On the panel's own clock (never this machine's speed): a change is sent once it has
    been still for 0.15 s, or 0.5 s after it began, whichever comes first (the defaults)."""
    from server.view import gui as gui_module

    clock = PanelClock()
    monkeypatch.setattr(gui_module, "time", clock)
    m = manager
    with panel_on_a_run(m) as (panel, _, _):
        # (times in binary fractions of a second, so that the sums are exact)
        for value in (0.08, 0.09, 0.1, 0.11, 0.12):  # a drag, a value every 1/16 s
            user_sets(panel.gain_slider, value)
            assert panel.flush(clock.now) == []
            clock.now += 0.0625
        t_last = clock.now - 0.0625
        assert panel.flush(t_last + 0.125) == []  # still within the debounce
        assert panel.flush(t_last + 0.1875) == [{"gain": 0.12}]
        assert panel.flush(t_last + 10.0) == []  # sent once
        # a drag that goes on (a value every 1/8 s): sent 0.5 s after it began, then again
        t0 = clock.now = 128.0
        for i in range(8):
            clock.now = t0 + 0.125 * i
            user_sets(panel.gain_slider, round(0.2 + 0.01 * i, 2))
            sent = panel.flush(clock.now)
            assert sent == ([{"gain": 0.24}] if i == 4 else []), (i, sent)
        assert panel.flush(clock.now + 0.1875) == [{"gain": 0.27}]
        assert patches(m) == [{"gain": 0.12}, {"gain": 0.24}, {"gain": 0.27}]


def test_alpha_slider_is_log_scale_and_its_number_follows(
    manager: FakeManager, view: LiveView
) -> None:
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    user_sets(view.panel.alpha_sliders[0], -2.0)
    assert view.panel.alpha_boxes[0].value == "0.01"
    wait_for(lambda: set_events(manager, run_id), what="the alpha event")
    assert set_events(manager, run_id) == [{"alpha": [0.01, 2e-5, 1.0]}]
    user_sets(view.panel.alpha_boxes[2], "0.5")
    assert view.panel.alpha_sliders[2].value == pytest.approx(np.log10(0.5), abs=0.03)
    wait_for(lambda: len(set_events(manager, run_id)) == 2, what="the second event")
    assert set_events(manager, run_id)[1] == {"alpha": [0.01, 2e-5, 0.5]}
    assert slider_to_alpha(view.panel.alpha_sliders[1].value) == pytest.approx(2e-5, rel=0.01)


def test_target_changes_live_and_invalid_values_are_reported(
    manager: FakeManager, view: LiveView
) -> None:
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    with at_once(view):
        user_sets(view.panel.schedule, "constant")
        user_sets(view.panel.target_px, -20.0)
    wait_for(lambda: set_events(manager, run_id), what="the target event")
    (payload,) = set_events(manager, run_id)
    assert payload["target"]["schedule"] == {"kind": "constant", "offset_px": [-20.0]}
    user_sets(view.panel.alpha_boxes[0], "-1")  # below the field's minimum
    assert "⚠" in view.panel.input_text and "α1" in view.panel.input_text
    assert "α1 ≥ 0" in view.panel.input_text
    wait_for(lambda: flushed(view), what="the bad value dealt with")
    assert len(patches(manager)) == 1  # never sent
    assert len(set_events(manager, run_id)) == 1  # never applied


def test_next_run_fields_are_locked_while_running_and_say_why(
    manager: FakeManager, view: LiveView
) -> None:
    panel = view.panel
    assert not panel.rho.disabled and not panel.preset.disabled
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: panel.rho.disabled and "next run" in panel.next_md.content, what="locked")
    assert panel.preset.disabled and panel.duration.disabled
    assert all(h.disabled for row in panel.j0 for h in row)
    assert "next run" in (panel.rho.hint or "") and "next run" in panel.next_md.content
    assert panel.start.disabled
    manager.stop(run_id)
    wait_for(lambda: not panel.rho.disabled, what="unlocked fields")


def test_start_submits_a_realtime_run_of_the_preset_with_the_gui_values(
    manager: FakeManager, view: LiveView
) -> None:
    panel = view.panel
    user_sets(panel.preset, "case2")
    assert panel.alpha_boxes[2].value == "1" and panel.alpha_boxes[1].value == "0"
    user_sets(panel.rho, 0.25)
    user_sets(panel.duration, 600.0)  # outlasts the test on a busy machine: it stops it
    user_sets(panel.j0[0][0], -8.0)
    user_clicks(panel.start)
    kind, config = manager.calls[-1]
    assert kind == "submit"
    assert config.pace == "realtime" and config.rho == 0.25 and config.duration_s == 600.0
    assert config.J0 == [[-8.0, -1.0]] and config.alpha == PRESETS["case2"][1].alpha
    run_id = manager.live_run_id()
    assert run_id is not None and manager.presets[run_id] == "case2"
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: panel.start.disabled, what="the panel to show the run live")
    user_clicks(panel.start)  # a second start while live: refused, said why
    assert "stop it first" in panel.message_text
    user_clicks(panel.pause)
    wait_for(lambda: view.state.status == "paused", what="paused")
    user_clicks(panel.resume)
    wait_for(lambda: view.state.status == "running", what="running again")
    user_clicks(panel.stop)
    wait_for(lambda: view.state.status == "stopped", what="stopped")
    kinds = [e.kind for e in manager.events[run_id]]
    assert kinds == ["pause", "resume", "stop"]


def test_reset_stops_the_run_and_restores_the_preset(manager: FakeManager, view: LiveView) -> None:
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    user_sets(view.panel.gain, "0.2")
    user_clicks(view.panel.reset)
    wait_for(lambda: view.state.run_id is None, what="the view to let go of the run")
    wait_for(lambda: manager.status[run_id] == "stopped", what="stopped")
    assert float(view.panel.gain.value) == PRESETS["case3"][1].gain
    assert pose_drawn(view, view.model.key("home").qpos)
    assert len(view.history) == 0


@pytest.fixture
def hand_driven(
    manager: FakeManager, monkeypatch: pytest.MonkeyPatch
) -> Iterator[tuple[LiveView, Callable[[], None]]]:
    """A view whose ticks the test makes (its thread does none) and a tick function; one
    client connected. The test then decides what happens between a tick's steps."""
    monkeypatch.setattr(LiveView, "_loop", lambda self: None)
    v = create_live_view(manager, ViewSettings(port=0))
    client = watcher(v.server)
    yield v, lambda: v._tick(time.monotonic())
    client.close()
    v.close()


def ticked_until(tick: Callable[[], None], cond: Callable[[], bool], what: str) -> None:
    wait_for(lambda: (tick(), cond())[1], what=what)


def test_reset_stops_the_run_the_view_shows_though_the_panel_has_not_synced_it(
    manager: FakeManager, hand_driven: tuple[LiveView, Callable[[], None]]
) -> None:
    """The panel's copy of the followed run is synced at the GUI rate (10 Hz), so for up to
    a tenth of a second after a run appears the panel does not know it: Reset must stop the
    run the view shows, not the one the panel last heard of."""
    view, tick = hand_driven
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    ticked_until(tick, lambda: view.state.status == "running", "running")
    view.panel.sync(RunState())  # as last synced before the run appeared
    user_clicks(view.panel.reset)
    tick()
    assert ("stop", run_id) in manager.calls
    assert view.state.run_id is None
    wait_for(lambda: manager.status[run_id] == "stopped", what="stopped")


def test_a_state_synced_after_reset_does_not_bring_the_run_values_back(
    manager: FakeManager, hand_driven: tuple[LiveView, Callable[[], None]]
) -> None:
    """A tick makes its state, then syncs the panel with it; a Reset clicked in between
    must still leave the preset's values (here K, changed meanwhile through the API)."""
    view, tick = hand_driven
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    ticked_until(tick, lambda: view.state.status == "running", "running")
    view.panel.sync(view.state)  # the panel shows the run: K = 0.05
    config = manager.patch(run_id, {"gain": 0.2})  # e.g. PATCH /api/runs/{id}
    before_click = dataclasses.replace(view.state, config=config)  # made by a tick …
    user_clicks(view.panel.reset)
    view.panel.sync(before_click)  # … that syncs it after the click
    tick()
    assert float(view.panel.gain.value) == PRESETS["case3"][1].gain
    assert view.panel.gain_slider.value == PRESETS["case3"][1].gain
    assert view.state.run_id is None and ("stop", run_id) in manager.calls


def test_a_panel_adopts_gain_changed_elsewhere(manager: FakeManager) -> None:
    m = manager
    with panel_on_a_run(m) as (panel, run_id, _):
        m.patch(run_id, {"gain": 0.3})  # e.g. from the REST API
        wait_for(lambda: (s := m.snapshot(run_id)) is not None and s.gain == 0.3, what="K")
        panel.sync(RunState(run_id, "running", m.snapshot(run_id)))
        assert panel.gain.value == "0.3" and panel.values().gain == 0.3
        assert panel.gain_slider.value == 0.3
        assert panel.flush(time.monotonic() + 10) == []  # nothing of its own to send
        # with the run's current config, the target is followed too
        target = {"schedule": {"kind": "sine", "amplitude_px": [15.0], "period_s": 4.0}}
        config = m.patch(run_id, {"target": target})
        panel.sync(RunState(run_id, "running", m.snapshot(run_id), config))
        assert (panel.schedule.value, panel.target_px.value, panel.period.value) == (
            "sine",
            15.0,
            4.0,
        )
        assert panel.period.visible


def test_pausing_at_the_next_cycle_is_cleared_once_the_status_says_paused(
    manager: FakeManager,
) -> None:
    m = manager
    with panel_on_a_run(m) as (panel, run_id, snap):
        user_clicks(panel.pause)
        assert panel.message_text == "pausing at the next cycle"
        panel.sync(RunState(run_id, "running", snap))  # not yet paused: still said
        assert panel.message_text == "pausing at the next cycle"
        panel.sync(RunState(run_id, "paused", snap))
        assert panel.message_text == ""
        user_clicks(panel.resume)
        assert panel.message_text == "resuming at the next cycle"
        panel.sync(RunState(run_id, "paused", snap))
        assert panel.message_text == "resuming at the next cycle"
        panel.sync(RunState(run_id, "running", snap))
        assert panel.message_text == ""


# --- with the real run manager and app --------------------------------------------------
def test_with_the_real_manager_gui_changes_are_stored_as_events(tmp_path: Any) -> None:
    from server.manager import RunManager
    from server.store import RunStore

    store = RunStore(tmp_path / "runs.sqlite3")
    manager = RunManager(store, image_every=2)
    manager.start()
    view = create_live_view(manager, ViewSettings(port=0))
    client = watcher(view.server)
    try:
        user_sets(view.panel.duration, 600.0)  # stopped by the test
        user_clicks(view.panel.start)
        wait_for(lambda: view.state.status == "running", 120.0, "running")
        run_id = view.state.run_id
        assert run_id is not None and view.state.preset == "case3"
        wait_for(lambda: view.image_rate.rate_hz(time.monotonic()) > 0, 120.0, "an image")
        user_sets(view.panel.gain, "1.2e-1")
        wait_for(
            lambda: any(e.payload == {"gain": 0.12} for e in store.events(run_id)),
            120.0,
            "the stored event",
        )
        user_clicks(view.panel.pause)
        wait_for(lambda: view.state.status == "paused", 120.0, "paused")
        user_clicks(view.panel.stop)
        wait_for(lambda: view.state.status == "stopped", 120.0, "stopped")
        assert [e.kind for e in store.events(run_id)] == ["set", "pause", "stop"]
    finally:
        client.close()
        view.close()
        manager.shutdown()
        store.close()


def test_the_app_starts_and_closes_the_view(tmp_path: Any) -> None:
    from fastapi.testclient import TestClient

    from server.app import create_app
    from server.settings import Settings

    for port in ports_to_ask_for():
        settings = Settings(data_dir=tmp_path / "data", web_dir=None, view_port=port)
        app = create_app(settings, view_factory=create_live_view)
        with TestClient(app):
            view = app.state.view
            if view is None and not port_is_free("127.0.0.1", port):
                continue  # taken since the probe (the app serves without its view then)
            assert isinstance(view, LiveView) and view.port == port
            assert not port_is_free("127.0.0.1", port)
        break
    assert wait_for(lambda: port_is_free("127.0.0.1", port), 120.0, "the port to be released")


def test_a_run_of_another_shape_is_shown_with_its_own_fields(
    manager: FakeManager, view: LiveView
) -> None:
    config = quick_config(
        feature_source="projection",
        active_joints=[2, 4, 6],
        J0=[[-10.0, -3.0, -1.0]],
        joint_ranges_deg={},
    )
    manager.submit(config, preset="case3")  # e.g. through the REST API
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: len(view.panel.j0[0]) == 3, what="three Ĵ(0) fields")
    assert [h.label for h in view.panel.j0[0]] == [
        "Ĵ(0) v/S2 [px/deg]",
        "Ĵ(0) v/E1 [px/deg]",
        "Ĵ(0) v/W1 [px/deg]",
    ]
    wait_for(lambda: view.plots.layout is not None and view.plots.layout.joints == (2, 4, 6))


# --- what the panel shows is what is used ------------------------------------------------
def test_re_picking_the_preset_restores_its_values_and_changes_are_marked(
    manager: FakeManager, view: LiveView
) -> None:
    panel = view.panel
    user_sets(panel.preset, "case1")
    assert [b.value for b in panel.alpha_boxes] == ["1", "0", "0"] and panel.changed == []
    assert panel.preset.options == tuple(PRESETS)
    user_sets(panel.alpha_boxes[0], "0")
    assert panel.preset.value == "case1 (modified)" and panel.changed == ["α1"]
    assert "modified from case1" in panel.preset_md.content and "α1" in panel.preset_md.content
    assert panel.config_for_start().alpha == (0.0, 0.0, 0.0)  # what the panel shows
    user_sets(panel.preset, "case1")  # picking the preset again restores it
    assert [b.value for b in panel.alpha_boxes] == ["1", "0", "0"]
    assert panel.preset.value == "case1" and panel.preset.options == tuple(PRESETS)
    assert "modified" not in panel.preset_md.content
    assert panel.config_for_start().alpha == (1.0, 0.0, 0.0)
    user_sets(panel.alpha_boxes[2], "abc")  # Start refuses invalid text and says why
    user_clicks(panel.start)
    assert "not started" in panel.message_text and "α3" in panel.message_text
    assert not [c for c in manager.calls if c[0] == "submit"]
    assert panel.preset.value == "case1 (modified)"


def test_after_a_run_the_preset_picked_again_is_what_starts(
    manager: FakeManager, view: LiveView
) -> None:
    panel = view.panel
    edited = preset(
        "case1", {"pace": "realtime", "feature_source": "projection", "alpha": [0.0, 0.0, 0.0]}
    )
    run_id = manager.submit(edited, preset="case1")  # e.g. through the REST API
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: panel.alpha_boxes[0].value == "0", what="the run's α shown")
    manager.stop(run_id)
    wait_for(lambda: not panel.start.disabled, what="Start enabled")
    assert panel.preset.value == "case1 (modified)" and "α1" in panel.changed
    user_sets(panel.preset, "case1")
    user_clicks(panel.start)
    kind, config = manager.calls[-1]
    assert kind == "submit" and config.alpha == (1.0, 0.0, 0.0)
    assert "(case1, real time)" in panel.message_text
    user_clicks(panel.stop)


def test_typed_alpha_and_k_are_validated_and_applied_exactly(
    manager: FakeManager, view: LiveView
) -> None:
    panel = view.panel
    run_id = manager.submit(quick_config(feature_source="projection"), preset="case3")
    wait_for(lambda: view.state.status == "running", what="running")
    user_sets(panel.alpha_boxes[2], "-1e9")
    assert "α3 [-]: -1e9 is out of range (allowed α3 ≥ 0); not applied" in panel.input_text
    assert panel.alpha_sliders[2].value == 0.0  # still α3 = 1
    for bad in ("nan", "abc", "", "-1"):
        user_sets(panel.alpha_boxes[2], bad)
        assert "⚠ α3 [-]" in panel.input_text, bad
    user_sets(panel.alpha_boxes[1], "3e-5")
    wait_for(lambda: flushed(view), what="the change dealt with")
    assert patches(manager) == []  # α3 still invalid: nothing of α is sent
    assert set_events(manager, run_id) == []
    user_sets(panel.alpha_boxes[2], "1e-1")
    assert panel.input_text == ""
    wait_for(lambda: set_events(manager, run_id), what="the alpha event")
    assert set_events(manager, run_id) == [{"alpha": [0.0, 3e-5, 0.1]}]
    assert panel.alpha_sliders[1].value == pytest.approx(np.log10(3e-5), abs=0.03)
    assert panel.alpha_boxes[1].value == "3e-5"  # left as typed
    user_sets(panel.gain, "0")
    assert "K [-]: 0 is out of range (allowed 0 < K ≤ 2)" in panel.input_text
    user_sets(panel.gain, "5e-3")
    wait_for(lambda: len(set_events(manager, run_id)) == 2, what="the gain event")
    assert set_events(manager, run_id)[1] == {"gain": 0.005}
    assert panel.gain_slider.value == 0.005 and panel.input_text == ""
    # numbers typed into the sliders' own boxes beyond their ends: refused, slider put back
    user_sets(panel.alpha_sliders[0], 5.0)
    assert "log₁₀ α1 box: 5 is out of range" in panel.input_text
    assert panel.alpha_sliders[0].value == ALPHA_LOG_OFF
    user_sets(panel.gain_slider, 19.0)
    assert "K [-]: 19 is out of range" in panel.input_text
    assert panel.gain_slider.value == 0.005
    wait_for(lambda: flushed(view), what="the refused values dealt with")
    assert len(patches(manager)) == 2
    assert len(set_events(manager, run_id)) == 2
    # the "applied … at the next cycle" line goes when the run ends
    assert panel.message_text.startswith("applied")
    manager.stop(run_id)
    wait_for(lambda: panel.message_text == "", what="the message to clear")


def test_the_method_is_chosen_for_the_next_run_and_locked_while_one_is_live(
    manager: FakeManager, view: LiveView
) -> None:
    panel = view.panel
    assert panel.method.value == "adaptive_wpinv" and not panel.method.disabled
    assert not any(h.disabled for h in panel.alpha_boxes)
    user_sets(panel.method, "adaptive_gradient_projection")
    wait_for(lambda: all(h.disabled for h in panel.alpha_boxes), what="α greyed out")
    assert "method" in panel.preset_md.content  # the panel differs from the preset
    user_sets(panel.feedforward, True)
    user_clicks(panel.start)
    kind, config = manager.calls[-1]
    assert kind == "submit"
    assert config.method == "adaptive_gradient_projection" and config.feedforward is True
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: panel.method.disabled and panel.feedforward.disabled, what="method locked")
    wait_for(lambda: "adaptive_gradient_projection" in panel.status_md.content, what="shown")
    assert all(h.disabled for h in panel.alpha_sliders)  # the live method has no α
    manager.stop(view.state.run_id or "")
    wait_for(lambda: not panel.method.disabled, what="method unlocked")
    user_sets(panel.preset, "case3")  # picking the preset again restores its method
    wait_for(lambda: panel.method.value == "adaptive_wpinv", what="preset's method")
    wait_for(lambda: not any(h.disabled for h in panel.alpha_boxes), what="α back")


def test_a_run_with_an_oracle_says_so_in_the_status(manager: FakeManager, view: LiveView) -> None:
    run_id = manager.submit(
        quick_config(feature_source="projection", method="calibrated_ibvs"), preset="case3"
    )
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: "`calibrated_ibvs` (oracle)" in view.panel.status_md.content, what="oracle")
    assert view.panel.method.value == "calibrated_ibvs"  # the followed run's method is shown
    manager.stop(run_id)


def test_a_preset_that_measures_j0_shows_no_j0_fields_and_starts_so(
    manager: FakeManager, view: LiveView
) -> None:
    panel = view.panel
    assert panel.j0 and not panel.j0_note.visible  # case3: Ĵ(0) typed in
    user_sets(panel.preset, "arm7_pose")
    assert panel.j0 == [] and panel.j0_note.visible
    assert panel.changed == []  # the panel shows the preset as it is
    config = panel.config_for_start()
    assert config.J0 is None and config.J0_init is not None and config.J0_init.kind == "explore"
    assert config.features == ["c0.u", "c0.v", "c1.u", "c1.v", "c2.u", "c2.v"]
    user_sets(panel.preset, "case3")
    assert len(panel.j0) == 1 and len(panel.j0[0]) == 2 and not panel.j0_note.visible


def test_a_saved_presets_name_in_the_status_is_escaped(
    manager: FakeManager, view: LiveView
) -> None:
    """A saved preset's name is typed by a client: it shows as typed, never as markdown."""
    run_id = manager.submit(quick_config(feature_source="projection"), preset="my__bold__ 1.")
    wait_for(lambda: view.state.status == "running", what="running")
    wait_for(lambda: r"(my\_\_bold\_\_ 1\.)" in view.panel.status_md.content, what="escaped")
    manager.stop(run_id)
