"""Plot buffers and layout: rows from snapshots, a bounded history over simulated time."""

from __future__ import annotations

import time
from typing import Any

import numpy as np
import pytest

from server.view.plots import (
    History,
    LivePlots,
    PlotLayout,
    plot_specs,
    range_label,
    series_labels,
)
from tests.support.snapshots import snap


def test_row_holds_the_plotted_values_by_name() -> None:
    layout = PlotLayout.of(snap())
    assert layout == PlotLayout((2, 6), 1, (6,), ("v",))
    cols = layout.columns()
    row = layout.row(snap())
    assert row.shape == (layout.width,) == (len(cols),)
    assert row[cols["theta_S2"]] == 30.0 and row[cols["theta_W1"]] == 50.0
    assert np.isnan(row[cols["lo_S2"]]) and np.isnan(row[cols["hi_S2"]])
    assert (row[cols["lo_W1"]], row[cols["hi_W1"]]) == (47.0, 53.0)
    assert row[cols["e_v"]] == 20.0
    assert (row[cols["Jhat_v_S2"]], row[cols["Jhat_v_W1"]]) == (-10.0, -1.0)
    assert (row[cols["J_v_S2"]], row[cols["J_v_W1"]]) == (-11.0, -5.5)
    assert (row[cols["Phi_S2"]], row[cols["Phi_W1"]]) == (2.0, 3.0)
    assert (row[cols["tau_S2"]], row[cols["tau_W1"]]) == (1.0, 5.0)


def test_a_snapshot_of_another_shape_is_refused() -> None:
    layout = PlotLayout.of(snap())
    other = snap(
        features=("u", "v"),
        x_px=np.array([1.0, 2.0]),
        e_px=np.array([1.0, 2.0]),
        xd_px=np.zeros(2),
        jhat=np.zeros((2, 2)),
        jtrue=np.zeros((2, 2)),
    )
    assert PlotLayout.of(other) != layout
    assert PlotLayout.of(other).feature_names() == ["u", "v"]
    with pytest.raises(ValueError, match="does not match the plot layout"):
        layout.row(other)


def test_plots_show_each_joint_with_its_range_and_the_paper_quantities() -> None:
    specs = plot_specs(PlotLayout.of(snap()))
    titles = [s.title for s in specs]
    assert titles[0] == "S2 angle [deg]"
    assert titles[1] == "W1 angle and its range [deg]"
    assert [c for c, *_ in specs[1].series] == ["theta_W1", "lo_W1", "hi_W1"]
    assert any("Ĵ" in t for t in titles) and any("Φ" in t for t in titles)
    assert any("N·m" in t for t in titles) and any("[px]" in t for t in titles)
    phi = next(s for s in specs if "Φ" in s.title)
    assert phi.log_y
    jac = next(s for s in specs if s.title.startswith("Ĵ (solid)"))
    assert [dashed for *_, dashed in jac.series] == [False, True, False, True]


def test_history_keeps_the_last_window_of_simulated_time() -> None:
    h = History(window_s=1.0)
    for k in range(100):
        assert h.append(k * 0.034, np.array([k]))
    t, rows = h.arrays(1)
    assert t[-1] == pytest.approx(99 * 0.034)
    assert t[0] >= t[-1] - 1.0 - 1e-9
    assert t[0] - 0.034 < t[-1] - 1.0
    np.testing.assert_array_equal(rows[:, 0], np.round(t / 0.034))


def test_history_ignores_a_repeated_snapshot_and_restarts_on_a_new_run() -> None:
    h = History(window_s=30.0)
    h.append(1.0, np.array([1.0]))
    assert not h.append(1.0, np.array([1.0]))
    h.append(2.0, np.array([2.0]))
    assert len(h) == 2
    h.append(0.0, np.array([0.0]))  # time went back: a new run
    t, rows = h.arrays(1)
    assert t.tolist() == [0.0] and rows.tolist() == [[0.0]]


def test_history_is_bounded_in_rows_too() -> None:
    h = History(window_s=30.0, max_rows=10)
    for k in range(50):
        h.append(k * 1e-3, np.zeros(2))
    assert len(h) == 10
    assert h.arrays(2)[1].shape == (10, 2)
    with pytest.raises(ValueError, match="window_s"):
        History(window_s=0.0)


def test_empty_history_gives_empty_arrays() -> None:
    t, rows = History().arrays(5)
    assert t.shape == (0,) and rows.shape == (0, 5)


def test_live_plots_rebuild_only_for_a_new_layout(server: Any) -> None:
    folder = server.gui.add_folder("plots")
    plots = LivePlots(server.gui, folder)
    layout = PlotLayout.of(snap())
    assert plots.ensure(layout)
    assert not plots.ensure(layout)
    h = History()
    for k in range(5):
        h.append(k * 0.034, layout.row(snap(k * 0.034)))
    plots.update(h)
    handle, _ = plots._handles[0]
    t, theta = handle.data
    np.testing.assert_allclose(t, np.arange(5) * 0.034)
    np.testing.assert_allclose(theta, 30.0)
    assert handle.scales is not None and handle.scales["x"]["time"] is False
    assert plots.ensure(PlotLayout.of(snap(active_joints=(2, 6), joint_ranges_deg={})))


def test_live_plots_are_never_sent_without_a_point(server: Any) -> None:
    """viser's uPlot takes a plot shown with no point for a NaN x range it never leaves."""
    plots = LivePlots(server.gui, server.gui.add_folder("plots"))
    layout = PlotLayout.of(snap())

    def sent() -> list[tuple[np.ndarray, ...]]:
        return [tuple(handle.data) for handle, _ in plots._handles]

    plots.ensure(layout)  # made before any data
    h = History()
    for when in ("made", "filled", "emptied"):
        for data in sent():
            assert all(len(a) == len(data[0]) >= 1 for a in data), when
            if when != "filled":  # one point at t = 0 with no value
                assert data[0].tolist() == [0.0] and np.isnan(np.concatenate(data[1:])).all()
        if when == "made":
            h.append(0.0, layout.row(snap()))
            h.append(0.1, layout.row(snap(0.1)))
        else:
            h.clear()
        plots.update(h)


def test_range_lines_are_labelled_with_their_values() -> None:
    layout = PlotLayout.of(snap())
    w1 = plot_specs(layout)[1]
    assert series_labels(w1, layout.columns(), None) == ["θ W1", "W1 min", "W1 max"]
    row = layout.row(snap())
    assert series_labels(w1, layout.columns(), row) == ["θ W1", "W1 min 47°", "W1 max 53°"]
    assert range_label("W1 min", float("nan")) == "W1 min"


def test_live_plots_label_the_range_and_have_dense_y_ticks(server: Any) -> None:
    plots = LivePlots(server.gui, server.gui.add_folder("plots"))
    layout = PlotLayout.of(snap())
    plots.ensure(layout)
    h = History()
    h.append(0.0, layout.row(snap()))
    plots.update(h)
    handle, _ = plots._handles[1]
    assert [s["label"] for s in handle.series[1:]] == ["θ W1", "W1 min 47°", "W1 max 53°"]
    order = handle.order
    h.append(0.1, layout.row(snap(0.1, joint_ranges_deg={"w1": (46.0, 54.0)})))  # live
    plots.update(h)
    # a new label makes the plot anew in its place (a browser that sees a plot's series
    # change stops drawing every plot), with the data so far
    new, _ = plots._handles[1]
    assert new is not handle and new.order == order
    assert [s["label"] for s in new.series[2:]] == ["W1 min 46°", "W1 max 54°"]
    assert len(new.data[0]) == 2
    assert new.axes is not None and new.axes[1]["space"] < 30  # uPlot's default: 30


def arm7_pose_snap(t_s: float = 0.0, **changes: object):  # type: ignore[no-untyped-def]
    """A 6 × 7 snapshot (three marker corners, every joint ranged), as an arm7_pose cycle."""
    from server.sim.config import soft_ranges

    rng = np.random.default_rng(0)
    jtrue = rng.normal(size=(6, 7))
    base: dict[str, object] = dict(
        features=("c0.u", "c0.v", "c1.u", "c1.v", "c2.u", "c2.v"),
        active_joints=(1, 2, 3, 4, 5, 6, 7),
        x_px=np.zeros(6),
        xd_px=np.zeros(6),
        e_px=np.arange(6, dtype=float),
        jhat=jtrue * 1.2,
        jtrue=jtrue,
        phi=np.eye(7),
        u_deg=np.zeros(7),
        joint_ranges_deg=soft_ranges(),
    )
    base.update(changes)
    return snap(t_s, **base)


def test_a_6_by_7_run_gets_a_plot_per_joint_and_no_curve_per_entry() -> None:
    layout = PlotLayout.of(arm7_pose_snap())
    specs = plot_specs(layout)
    joints = [s for s in specs if s.joint]
    assert [s.title for s in joints] == [
        f"{a} angle and its range [deg]" for a in ("S1", "S2", "S3", "E1", "E2", "W1", "W2")
    ]
    assert all(len(s.series) == 3 for s in joints)
    titles = [s.title for s in specs]
    assert "Ĵ's error ‖Ĵ−J‖/‖J‖ (6 × 7) [-]" in titles
    assert not any(t.startswith("Ĵ (solid)") for t in titles)  # 84 curves: the table instead
    error = next(s for s in specs if s.title.startswith("Image error"))
    assert [label for _, label, _, _ in error.series] == [
        "e c0.u",
        "e c0.v",
        "e c1.u",
        "e c1.v",
        "e c2.u",
        "e c2.v",
    ]
    row = layout.row(arm7_pose_snap())
    assert row[layout.columns()["Jerr"]] == pytest.approx(0.2)


def test_paper_layout_keeps_its_entry_curves_and_gets_the_error() -> None:
    layout = PlotLayout.of(snap())
    titles = [s.title for s in plot_specs(layout)]
    assert "Ĵ (solid) vs true J (dashed) [px/deg]" in titles
    assert "Ĵ's error ‖Ĵ−J‖/‖J‖ (1 × 2) [-]" in titles
    row = layout.row(snap())
    want = np.linalg.norm([[1.0, 4.5]]) / np.linalg.norm([[-11.0, -5.5]])
    assert row[layout.columns()["Jerr"]] == pytest.approx(want)


def test_history_sends_at_most_max_points_and_keeps_the_same_rows() -> None:
    h = History(window_s=1000.0)
    for k in range(1000):
        h.append(k * 0.034, np.array([float(k)]))
    t, rows = h.arrays(1, 100)
    assert len(t) <= 100 and rows[-1, 0] == 999.0 and rows[0, 0] == 0.0
    h.append(1000 * 0.034, np.array([1000.0]))
    _, rows2 = h.arrays(1, 100)
    kept = set(rows[:-1, 0]) - {0.0}
    assert kept <= set(rows2[:, 0])  # a row once kept is kept again: no shimmer
    assert h.arrays(1)[1].shape == (1001, 1)


def test_large_layouts_get_compact_joint_plots_and_a_bounded_rate(server: Any) -> None:
    from server.view.plots import COMPACT_HEIGHT_PX, MAX_PLOT_POINTS, PLOT_BUDGET_BYTES_S

    plots = LivePlots(server.gui, server.gui.add_folder("plots"))
    layout = PlotLayout.of(arm7_pose_snap())
    plots.ensure(layout)
    heights = [h.height for h, _ in plots._handles]
    assert heights[:7] == [COMPACT_HEIGHT_PX] * 7 and heights[7] > COMPACT_HEIGHT_PX
    h = History(window_s=1000.0)
    for k in range(2000):
        h.append(k * 0.034, layout.row(arm7_pose_snap(k * 0.034)))
    plots.update(h)
    assert all(len(handle.data[0]) <= MAX_PLOT_POINTS for handle, _ in plots._handles)
    assert plots.last_bytes > 0
    rate = plots.rate_hz(5.0)
    assert 1.0 <= rate <= 5.0
    assert rate * plots.last_bytes <= PLOT_BUDGET_BYTES_S or rate == 1.0
    small = LivePlots(server.gui, server.gui.add_folder("small"))
    small.ensure(PlotLayout.of(snap()))
    assert all(handle.height == 200 for handle, _ in small._handles)


class _Feed:
    """A live 6 × 7 run as the view sees it: a new snapshot at every look (no thread)."""

    def __init__(self) -> None:
        self.t_s = 0.0

    def snapshot(self, run_id: str | None = None):  # type: ignore[no-untyped-def]
        self.t_s += 0.034
        return arm7_pose_snap(self.t_s, qpos=np.zeros(7))

    def live_run_id(self) -> str:
        return "r"

    def image_snapshot(self, run_id: str | None = None) -> None:
        return None

    def current_config(self, run_id: str) -> None:
        return None

    def is_active(self, run_id: str) -> bool:
        return True

    def is_paused(self, run_id: str) -> bool:
        return False

    def subscribe(self, callback: Any) -> None:
        pass


def test_the_view_keeps_its_plot_data_within_the_budget_on_a_fake_clock() -> None:
    # the view's own tick, driven by a clock of the test's (its thread stopped): what the
    # plots send per second is a property of the limiter, not of the machine's speed
    from server.view import ViewSettings, create_live_view
    from server.view.plots import PLOT_BUDGET_BYTES_S
    from server.view.view import RATE_WINDOW_S
    from tests.support.viser_client import watcher

    view = create_live_view(_Feed(), ViewSettings(port=0))  # type: ignore[arg-type]
    client = watcher(view.server)  # the view draws (and sends plots) only for a client
    try:
        view._stop.set()
        view._thread.join(120.0)
        assert not view._thread.is_alive()
        hz = view.settings.rate_hz
        start = time.monotonic() + 100.0  # after every time the thread's ticks have seen
        worst = 0.0
        for k in range(int(40.0 * hz)):  # 40 s of the view's 60 Hz loop
            now = start + k / hz
            view._tick(now)
            if k / hz > 35.0:  # after the history has filled its window (30 s)
                worst = max(worst, view.plot_bytes.rate_hz(now))
        refresh = view.plots.last_bytes
        assert refresh * view.settings.plot_hz > PLOT_BUDGET_BYTES_S  # the limiter is needed
        assert view.plots.bytes_sent > 0 and worst > 0.0
        # at most the budget, plus the refreshes a window's two edges may hold (the view
        # refreshes at its loop's ticks, up to one tick after each refresh is due)
        assert worst <= PLOT_BUDGET_BYTES_S + 2 * refresh / RATE_WINDOW_S
        assert worst < refresh * view.settings.plot_hz / 2  # far below the unlimited rate
    finally:
        client.close()
        view.close()


def test_a_joint_view_follows_the_motion_and_draws_only_near_limits() -> None:
    from server.figures import MIN_JOINT_SPAN_DEG, NEAR_LIMIT_SPANS
    from server.view.plots import joint_view

    # S1 moving 3° in its ±167° range: the y range is the motion's, the limits far
    far = joint_view(np.array([10.0, 11.5, 13.0]), -167.0, 167.0)
    assert far is not None and not far.near_lo and not far.near_hi
    assert 8.0 < far.lo < 10.0 and 13.0 < far.hi < 15.0
    # a limit within NEAR_LIMIT_SPANS spans of the motion is in view
    near = joint_view(np.array([10.0, 13.0]), 10.0 - NEAR_LIMIT_SPANS * 3.0, 167.0)
    assert near is not None and near.near_lo and not near.near_hi
    assert near.lo < 10.0 - NEAR_LIMIT_SPANS * 3.0
    # a joint that hardly moves gets at least the minimum span, centred on it
    still = joint_view(np.array([30.0, 30.00001]), np.nan, np.nan)
    assert still is not None and still.hi - still.lo >= MIN_JOINT_SPAN_DEG
    assert still.lo < 30.0 < still.hi
    assert joint_view(np.array([np.nan]), 0.0, 1.0) is None


def test_a_7_joint_run_plots_its_motion_not_its_far_range(server: Any) -> None:
    plots = LivePlots(server.gui, server.gui.add_folder("plots"))
    layout = PlotLayout.of(arm7_pose_snap())
    plots.ensure(layout)
    h = History()
    for k in range(20):
        theta = np.array([5.0 + 0.1 * k, -20.0, 3.0, 80.0, 0.0, 40.0, 0.0])
        h.append(k * 0.1, layout.row(arm7_pose_snap(k * 0.1, theta_deg=theta)))
    plots.update(h)
    s1, _ = plots._handles[0]
    labels = [s["label"] for s in s1.series[1:]]
    assert labels[1].startswith("S1 min") and labels[1].endswith("(far)")
    _, theta, lo, hi = s1.data
    assert np.isfinite(theta).all() and np.isnan(lo).all() and np.isnan(hi).all()
    assert s1.scales is not None
    y_lo, y_hi = s1.scales["y"]["range"]
    assert y_lo < 5.0 and y_hi > 6.9 and y_hi - y_lo < 10.0  # not ±167°
    # more motion inside the range: the same plot; motion out of it: made anew
    h.append(2.0, layout.row(arm7_pose_snap(2.0, theta_deg=np.r_[6.0, np.zeros(6)])))
    plots.update(h)
    assert plots._handles[0][0] is s1
    h.append(2.1, layout.row(arm7_pose_snap(2.1, theta_deg=np.r_[30.0, np.zeros(6)])))
    plots.update(h)
    moved, _ = plots._handles[0]
    assert moved is not s1 and moved.order == s1.order
    assert moved.scales is not None and moved.scales["y"]["range"][1] > 30.0


def test_linear_y_axes_have_no_tick_finer_than_their_labels_show(server: Any) -> None:
    from server.view.plots import Y_INCRS

    plots = LivePlots(server.gui, server.gui.add_folder("plots"))
    plots.ensure(PlotLayout.of(snap()))
    for spec, (handle, _) in zip(plots._specs, plots._handles, strict=True):
        assert handle.axes is not None
        y = handle.axes[1]
        if spec.log_y:
            assert "incrs" not in y
        else:
            assert tuple(y["incrs"]) == Y_INCRS
    assert min(Y_INCRS) == 0.001 and list(Y_INCRS) == sorted(Y_INCRS)


def test_a_paused_run_shows_its_last_cycle_in_every_plot_on_a_fake_clock() -> None:
    # the plots lagging a paused run would be the server's fault if this failed: the view
    # sends the newest cycle within a refresh (at least 1 Hz whatever the budget)
    from server.view import ViewSettings, create_live_view
    from tests.support.viser_client import watcher

    class Pausing(_Feed):
        paused = False
        last: Any = None

        def snapshot(self, run_id: str | None = None):  # type: ignore[no-untyped-def]
            if not self.paused or self.last is None:
                self.last = super().snapshot(run_id)
            return self.last

        def is_paused(self, run_id: str) -> bool:
            return self.paused

    feed = Pausing()
    view = create_live_view(feed, ViewSettings(port=0))  # type: ignore[arg-type]
    client = watcher(view.server)
    try:
        view._stop.set()
        view._thread.join(120.0)
        assert not view._thread.is_alive()
        hz = view.settings.rate_hz
        start = time.monotonic() + 100.0
        k = 0
        for k in range(int(45.0 * hz)):  # 45 s: past the history's 30 s window
            view._tick(start + k / hz)
        feed.paused = True
        for j in range(1, int(2.0 * hz)):  # 2 s paused
            view._tick(start + (k + j) / hz)
        last_t = feed.last.t_s
        assert last_t > 40.0
        for handle, _ in view.plots._handles:
            assert handle.data[0][-1] == pytest.approx(last_t)
    finally:
        client.close()
        view.close()
