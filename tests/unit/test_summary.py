"""Run summaries computed from sample rows."""

import numpy as np
import pytest

from server.sim.columns import sample_columns
from server.sim.config import preset
from server.sim.summary import settle_time_s, summarize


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
    assert s["final_error_px"] == 0.25
    assert s["motion_share"] == pytest.approx({"s2": 0.25, "w1": 0.75})
    # measured: θ6 moves 2 + 1.5 + 7.5 = 11°, θ2 not at all
    assert s["measured_motion_deg"] == pytest.approx({"s2": 0.0, "w1": 11.0})
    assert s["measured_motion_share"] == pytest.approx({"s2": 0.0, "w1": 1.0})
    w1 = s["joint_ranges"]["w1"]
    assert w1["samples_outside"] == 2
    assert w1["max_excursion_deg"] == pytest.approx(1.0)
    assert w1["min_reached_deg"] == 46.0 and w1["max_reached_deg"] == 53.5
    assert s["peak_abs_tau_Nm"]["s2"] == 42.0
    assert summarize(cfg, cols, rows[:0]) == {"n_samples": 0}
