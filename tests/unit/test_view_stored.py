"""A stored run read back for replay: times, angles, snapshots, events in force, the cursor."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.sim.config import preset
from server.store import RunStore
from server.view.plots import PlotLayout
from server.view.replay import cursor_data, speed_of
from server.view.stored import event_label, load_stored_run, qpos_of, replayable_runs
from tests.support.stored_runs import HOME_DEG, store_run, swing_deg


def test_a_stored_run_gives_the_stored_angles_at_any_time(
    store: RunStore, model: mujoco.MjModel
) -> None:
    run_id = store_run(store)
    run = load_stored_run(store, run_id)
    assert run.status == "finished" and run.preset == "case3" and run.stride == 1
    assert run.n == preset("case3", {"duration_s": 4.0}).n_cycles
    assert run.index_at(-1.0) == 0 and run.index_at(100.0) == run.n - 1
    i = run.index_at(1.0)
    assert run.t_s[i] <= 1.0 < run.t_s[i + 1]
    np.testing.assert_allclose(run.theta_deg(i), swing_deg(run.t_s[[i]])[0])
    snap = run.snapshot(i, model, model.key("home").qpos)
    np.testing.assert_allclose(snap.qpos, np.radians(swing_deg(run.t_s[[i]])[0]))
    assert snap.active_joints == (2, 6) and snap.features == ("v",)
    assert snap.e_px[0] == pytest.approx(2.0 * math.sin(run.t_s[i]))
    assert math.isnan(snap.tracked_xy_px[0]) and snap.tracked_xy_px[1] == snap.x_px[0]
    assert snap.points == ("center",) and snap.tracked_points_px is not None
    np.testing.assert_array_equal(snap.tracked_points_px[0], snap.tracked_xy_px)
    # the plot row of a rebuilt snapshot is the live view's
    row = PlotLayout.of(snap).row(snap)
    assert row.shape == (PlotLayout.of(snap).width,)


def test_events_are_marks_and_set_the_values_in_force(store: RunStore) -> None:
    events = [
        (1.5, "set", {"gain": 0.2}),
        (2.5, "set", {"alpha": [0.0, 1e-4, 1.0], "joint_ranges_deg": {"w1": [45.0, 55.0]}}),
        (3.0, "pause", {}),
    ]
    run = load_stored_run(store, store_run(store, events=events))
    assert [(m.t_s, m.label) for m in run.events] == [(1.5, "K"), (2.5, "α, range"), (3.0, "⏸")]
    assert run.in_force(1.0)["gain"] == 0.05
    assert run.in_force(2.0)["gain"] == 0.2
    late = run.in_force(2.6)
    assert late["alpha"] == (0.0, 1e-4, 1.0) and late["joint_ranges_deg"] == {"w1": (45.0, 55.0)}
    assert run.in_force(2.0)["joint_ranges_deg"] == {"w1": (47.0, 53.0)}


def test_only_ended_runs_with_samples_are_replayable(store: RunStore) -> None:
    done = store_run(store)
    stopped = store_run(store, status="stopped")
    live = store.create_run({}, status="running")
    empty = store.create_run({}, status="running")
    store.finish_run(empty, "failed", reason="x")
    assert [r.id for r in replayable_runs(store)] == [stopped, done]
    with pytest.raises(ValueError, match="ended runs only"):
        load_stored_run(store, live)
    with pytest.raises(ValueError, match="no stored samples"):
        load_stored_run(store, empty)
    with pytest.raises(KeyError):
        load_stored_run(store, "0" * 32)


def test_a_long_run_is_read_every_kth_cycle(store: RunStore) -> None:
    run = load_stored_run(store, store_run(store), max_rows=40)
    assert run.stride == math.ceil(preset("case3", {"duration_s": 4.0}).n_cycles / 40)
    assert run.n <= 40
    assert run.period_s == pytest.approx(run.stride * 0.034)


def test_qpos_of_sets_the_arm_joints_by_name(model: mujoco.MjModel) -> None:
    q = qpos_of(model, HOME_DEG + 1.0, np.zeros(model.nq))
    np.testing.assert_allclose(np.degrees(q[:7]), HOME_DEG + 1.0)


def test_event_labels_and_speeds() -> None:
    assert event_label("set", {"gain": 1, "alpha": 2}) == "K, α"
    assert event_label("stop", {}) == "■" and event_label("odd", {}) == "odd"
    assert [speed_of(s) for s in ("0.25×", "1×", "8×")] == [0.25, 1.0, 8.0]


def test_the_cursor_is_a_vertical_line_and_the_curves_run_on() -> None:
    t = np.array([0.0, 1.0, 2.0, 3.0])
    y = np.array([0.0, 10.0, 20.0, 30.0])
    x, curve, cursor = cursor_data(t, [y], 1.5)
    np.testing.assert_array_equal(x, [0.0, 1.0, 1.5, 1.5, 1.5, 2.0, 3.0])
    np.testing.assert_array_equal(curve, [0.0, 10.0, 15.0, 15.0, 15.0, 20.0, 30.0])
    np.testing.assert_array_equal(cursor, [0, 0, 0, 1, 0, 0, 0])  # up at t = 1.5 and down
    # nothing is NaN (uPlot would draw nothing), a NaN column included
    _, gaps, _ = cursor_data(t, [np.array([1.0, np.nan, 3.0, 4.0])], 0.5)
    assert np.isfinite(gaps[[0, 2, 3, 4]]).all()


def test_a_stored_6_by_7_run_gives_every_tracked_point(
    store: RunStore, model: mujoco.MjModel
) -> None:
    from server.camera_image import image_points
    from server.view.replay import complete_points
    from server.view.scene import SceneLayout

    cfg = preset("arm7_pose", {"duration_s": 1.0})
    run = load_stored_run(store, store_run(store, cfg, preset_name="arm7_pose"))
    assert run.features == ("c0.u", "c0.v", "c1.u", "c1.v", "c2.u", "c2.v")
    snap = run.snapshot(3, model, model.key("home").qpos)
    assert snap.points == ("c0", "c1", "c2") and snap.jhat.shape == (6, 7)
    assert snap.tracked_points_px is not None
    np.testing.assert_allclose(snap.tracked_points_px.ravel(), snap.x_px)
    data = mujoco.MjData(model)
    data.qpos[:] = snap.qpos
    mujoco.mj_forward(model, data)
    done = complete_points(snap, model, data, SceneLayout.of(model, "hand_camera"), (320, 240))
    assert done.truth_points_px is not None and np.all(np.isfinite(done.truth_points_px))
    np.testing.assert_allclose(done.tracked_points_px, snap.tracked_points_px)
    assert [p.name for p in image_points(done)] == ["c0", "c1", "c2"]
    # the marker's corners project to distinct places (each its own site)
    assert len({tuple(np.round(p, 1)) for p in done.truth_points_px}) == 3
