"""Run summaries computed from sample rows."""

import numpy as np
import pytest

from server.sim.columns import sample_columns
from server.sim.config import preset
from server.sim.summary import motion_shares, range_use, settle_time_s, summarize


def test_settle_time() -> None:
    t = np.arange(10) * 0.1
    err = np.array([5, 4, 3, 2, 0.5, 2, 0.5, 0.4, 0.3, 0.2])
    assert settle_time_s(t, err, 0.0, 1.0) == pytest.approx(0.6)
    assert settle_time_s(t, err, 0.65, 1.0) == 0.0
    assert settle_time_s(t, np.full(10, 3.0), 0.0, 1.0) is None
    assert settle_time_s(t, err, 5.0, 1.0) is None


def test_summary_from_synthetic_rows() -> None:
    cfg = preset("case3")
    cols = sample_columns(cfg)
    rows = np.zeros((4, len(cols)))
    rows[:, cols.index("t_s")] = np.arange(4) * 0.034
    rows[:, cols.index("e_1_px")] = [10.0, 5.0, 1.0, -0.25]
    rows[:, cols.index("u_2_deg")] = [0.1, -0.1, 0.0, 0.0]
    rows[:, cols.index("u_6_deg")] = [0.3, 0.3, 0.0, 0.0]
    rows[:, cols.index("theta_6_deg")] = [50.0, 52.0, 53.5, 46.0]
    rows[:, cols.index("tau_2_Nm")] = [-40.0, -42.0, -41.0, -40.0]
    s = summarize(cfg, cols, rows)
    assert s.final_error_px == 0.25
    assert s.final_abs_error_px == {"v": 0.25}
    assert s.sim_time_s == 0.136  # 4 × 34 ms
    longer = np.zeros((118, len(cols)))
    longer[:, cols.index("t_s")] = np.arange(118) * 0.034  # 117 · 0.034 + 0.034 = 4.01…05
    assert summarize(cfg, cols, longer).sim_time_s == 4.012  # without the float noise
    assert (s.features, s.joints) == (["v"], ["s2", "w1"])
    assert s.motion_share == pytest.approx({"s2": 0.25, "w1": 0.75})
    # measured: θ6 moves 2 + 1.5 + 7.5 = 11°, θ2 not at all
    assert s.measured_motion_deg == pytest.approx({"s2": 0.0, "w1": 11.0})
    assert s.measured_motion_share == pytest.approx({"s2": 0.0, "w1": 1.0})
    w1 = s.joint_ranges["w1"]
    assert w1.samples_outside == 2
    assert w1.max_excursion_deg == pytest.approx(1.0)
    assert w1.min_reached_deg == 46.0 and w1.max_reached_deg == 53.5
    assert w1.range_deg == (47.0, 53.0)
    assert s.peak_abs_tau_Nm["s2"] == 42.0
    assert set(s.peak_abs_tau_Nm) == {"s1", "s2", "s3", "e1", "e2", "w1", "w2"}
    empty = summarize(cfg, cols, rows[:0])
    assert empty.n_samples == 0 and empty.final_error_px is None and empty.motion_share == {}


def test_nothing_moved_leaves_the_share_undefined() -> None:
    """No motion at all: each share is None (undefined), not 0.0."""
    cfg = preset("case3")
    cols = sample_columns(cfg)
    rows = np.zeros((5, len(cols)))
    rows[:, cols.index("t_s")] = np.arange(5) * 0.034
    rows[:, cols.index("theta_6_deg")] = 50.0
    s = summarize(cfg, cols, rows)
    assert s.total_motion_deg == {"s2": 0.0, "w1": 0.0}
    assert s.motion_share == {"s2": None, "w1": None}
    assert s.measured_motion_share == {"s2": None, "w1": None}
    assert motion_shares({"a": 0.0, "b": 2.0}) == {"a": 0.0, "b": 1.0}


def test_the_summary_is_sized_by_the_runs_features_and_joints() -> None:
    """Two features and three active joints: per-feature and per-joint values follow."""
    cfg = preset(
        "case1",
        {
            "features": ["u", "v"],
            "active_joints": [2, 4, 6],
            "J0": [[-1.0, 0.0, -1.0], [0.0, -1.0, -1.0]],
            "target": {
                "schedule": {"kind": "steps", "steps": [{"t_s": 0.1, "offset_px": [1.0, 2.0]}]}
            },
        },
    )
    cols = sample_columns(cfg)
    rows = np.zeros((3, len(cols)))
    rows[:, cols.index("e_1_px")] = [3.0, 2.0, -1.5]
    rows[:, cols.index("e_2_px")] = [1.0, 1.0, 0.5]
    rows[:, cols.index("u_4_deg")] = [1.0, 1.0, 0.0]
    s = summarize(cfg, cols, rows)
    assert s.features == ["u", "v"] and s.joints == ["s2", "e1", "w1"]
    assert s.final_abs_error_px == {"u": 1.5, "v": 0.5}
    assert s.final_error_px == 1.5
    assert s.motion_share == {"s2": 0.0, "e1": 1.0, "w1": 0.0}


def test_range_use() -> None:
    use = range_use(np.array([46.0, 50.0, 54.5]), 47.0, 53.0)
    assert (use.samples_outside, use.max_excursion_deg) == (2, 1.5)
    inside = range_use(np.array([48.0, 52.0]), 47.0, 53.0)
    assert (inside.samples_outside, inside.max_excursion_deg) == (0, 0.0)
