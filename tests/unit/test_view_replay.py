"""The replay's plots of a whole stored run: every peak kept, y ranges as live, exact posture."""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
import pytest

from server.sim.config import preset
from server.store import RunStore
from server.view.plots import PlotLayout, joint_view
from server.view.replay import ReplayPlots, load_replay, plot_columns, replay_plot_rows
from server.view.stored import load_stored_run
from tests.support.stored_runs import store_run

PEAK_K = 37
"""The cycle of the runs' one-cycle peaks: no multiple of the strides here (2, 3)."""


def peaked_run(store: RunStore, name: str) -> str:
    """A stored ``name`` run whose W1 torque is 99 N·m at cycle `PEAK_K` alone and whose
    image error is −50 px there; W1's range becomes [40°, 60°] at t = 1 s."""
    cfg = preset(name, {"duration_s": 4.0 if name == "case3" else 2.0})
    ranges = {**{k: list(v) for k, v in cfg.joint_ranges_deg.items()}, "w1": [40.0, 60.0]}
    peaks = {(PEAK_K, "tau_6_Nm"): 99.0, (PEAK_K, "e_1_px"): -50.0}
    events = [(1.0, "set", {"joint_ranges_deg": ranges})]
    return store_run(store, cfg, preset_name=name, events=events, peaks=peaks)


@pytest.mark.parametrize("name", ["case3", "arm7_pose"])
def test_the_plotted_values_of_stored_rows_are_the_live_rows_of_their_snapshots(
    store: RunStore, model: mujoco.MjModel, name: str
) -> None:
    run = load_stored_run(store, peaked_run(store, name))
    home = model.key("home").qpos
    layout = PlotLayout.of(run.snapshot(0, model, home))
    got = plot_columns(run, layout, run.table.rows)
    want = np.vstack([layout.row(run.snapshot(i, model, home)) for i in range(run.n)])
    np.testing.assert_array_equal(got, want)  # NaN where the live row has NaN
    cols = layout.columns()
    late = run.t_s >= 1.0
    assert (got[late, cols["lo_W1"]] == 40.0).all() and (got[~late, cols["lo_W1"]] != 40.0).all()


@pytest.mark.parametrize("name", ["case3", "arm7_pose"])
def test_a_one_cycle_peak_of_a_long_run_is_in_the_replay_plots(
    store: RunStore, model: mujoco.MjModel, name: str
) -> None:
    run_id = peaked_run(store, name)
    run = load_stored_run(store, run_id, max_rows=40)  # every 2nd or 3rd cycle
    assert run.stride > 1 and PEAK_K % run.stride != 0
    assert 99.0 not in run.table.tau_Nm(6)  # the posture track misses the peak cycle
    layout, t, rows = replay_plot_rows(store, run, model, model.key("home").qpos, points=40)
    cols = layout.columns()
    assert rows.shape == (40, layout.width) and t.shape == (40,)
    assert np.all(np.diff(t) >= 0.0)  # uPlot's x ascends
    assert rows[:, cols["tau_W1"]].max() == 99.0
    e = cols[f"e_{layout.feature_names()[0]}"]
    assert rows[:, e].min() == -50.0
    # the peak is drawn within its bucket of cycles
    at = t[rows[:, cols["tau_W1"]] == 99.0]
    period = run.config.control_period_s if run.config is not None else 0.034
    assert np.all(np.abs(at - PEAK_K * period) <= run.n_stored / 10 * period)
    # a short run is plotted as stored, row for row
    _, t_all, all_rows = replay_plot_rows(
        store, load_stored_run(store, run_id), model, model.key("home").qpos, points=100_000
    )
    assert all_rows.shape[0] == run.n_stored
    np.testing.assert_array_equal(t_all, np.arange(run.n_stored) * period)


@pytest.mark.parametrize("max_rows", [100_000, 40])
def test_one_read_gives_the_posture_track_and_the_plots_of_two(
    store: RunStore, model: mujoco.MjModel, max_rows: int
) -> None:
    run_id = peaked_run(store, "arm7_pose")
    home = model.key("home").qpos
    run, layout, t, rows = load_replay(store, run_id, model, home, points=40, max_rows=max_rows)
    track = load_stored_run(store, run_id, max_rows=max_rows)
    assert run.stride == track.stride and run.n_stored == track.n_stored == 59
    assert run.table.columns == track.table.columns and run.features == track.features
    np.testing.assert_array_equal(run.table.rows, track.table.rows)
    np.testing.assert_array_equal(run.t_s, track.t_s)
    assert run.events == track.events
    want_layout, want_t, want_rows = replay_plot_rows(store, track, model, home, points=40)
    assert layout == want_layout
    np.testing.assert_array_equal(t, want_t)
    np.testing.assert_array_equal(rows, want_rows)
    assert rows[:, layout.columns()["tau_W1"]].max() == 99.0


def test_the_replayed_posture_is_the_stored_row_of_its_cycle(
    store: RunStore, model: mujoco.MjModel
) -> None:
    run_id = peaked_run(store, "case3")
    columns, stored = store.samples(run_id)
    theta = [columns.index(f"theta_{j}_deg") for j in range(1, 8)]
    home = model.key("home").qpos
    for max_rows in (100_000, 40):  # every cycle held; a posture track of every k-th
        run = load_stored_run(store, run_id, max_rows=max_rows)
        for t in (0.0, 0.5, 1.0 + 1e-4, PEAK_K * 0.034, run.duration_s):
            i = run.index_at(t)
            k = int(run.table["k"][i])
            assert k == round(run.t_s[i] / 0.034) and run.t_s[i] <= t + 1e-9
            assert t - run.t_s[i] < run.stride * 0.034  # the held cycle at or before t
            snap = run.snapshot(i, model, home)
            row = stored[k]  # the store's row of that cycle
            np.testing.assert_array_equal(snap.theta_deg, row[theta])
            np.testing.assert_array_equal(snap.qpos[:7], np.radians(row[theta]))


def test_replay_joint_plots_follow_the_motion_and_name_far_limits(
    server: Any, store: RunStore, model: mujoco.MjModel
) -> None:
    run = load_stored_run(store, peaked_run(store, "arm7_pose"), max_rows=40)
    layout, t, rows = replay_plot_rows(store, run, model, model.key("home").qpos, points=40)
    plots = ReplayPlots(server.gui, layout, t, rows)
    cols = layout.columns()
    by_title = {spec.title.split()[0]: k for k, spec in enumerate(plots.specs) if spec.joint}
    assert len(by_title) == 7
    for a in ("S1", "S2", "W1"):
        k = by_title[a]
        handle, _, _ = plots.handles[k]
        theta = rows[:, cols[f"theta_{a}"]]
        view = joint_view(theta, rows[-1, cols[f"lo_{a}"]], rows[-1, cols[f"hi_{a}"]])
        assert view is not None
        assert plots.y_ranges[k] == (view.lo, view.hi)
        assert handle.scales is not None and tuple(handle.scales["y"]["range"]) == (
            view.lo,
            view.hi,
        )
        lo, hi = plots.y_ranges[k] or (0.0, 0.0)
        assert lo <= theta.min() and theta.max() <= hi  # the whole motion in view
        if a != "W1":  # a far range is not in view
            assert hi - lo < 0.5 * (rows[-1, cols[f"hi_{a}"]] - rows[-1, cols[f"lo_{a}"]])
    # S1 stands still in its ±167° range: a narrow y range, both limits far (named)
    s1, _, _ = plots.handles[by_title["S1"]]
    labels = [s["label"] for s in s1.series[1:]]
    assert labels[1].startswith("S1 min") and labels[1].endswith("(far)")
    assert labels[2].startswith("S1 max") and labels[2].endswith("(far)")
    lo, hi = plots.y_ranges[by_title["S1"]] or (0.0, 0.0)
    assert hi - lo < 5.0
    # W1 swings ±8° about 50° in [40°, 60°] (set at t = 1 s): both limits near, drawn
    w1, _, _ = plots.handles[by_title["W1"]]
    w1_labels = [s["label"] for s in w1.series[1:]]
    assert w1_labels[1] == "W1 min 40°" and w1_labels[2] == "W1 max 60°"
    lo, hi = plots.y_ranges[by_title["W1"]] or (0.0, 0.0)
    assert lo < 40.0 and hi > 60.0
    # the cursor series still rides on its own scale, and τ's plot holds the peak
    tau = next(h for h, _, spec in plots.handles if spec.title.startswith("Torque"))
    assert max(np.nanmax(np.asarray(s)) for s in tau.data[1:-1]) == 99.0
    plots.set_cursor(1.0)
    assert plots.cursor_of() == pytest.approx(1.0)
