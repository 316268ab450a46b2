"""The reproduction's methods section: metrics, claims, tables and the overlay figure."""

from pathlib import Path

import numpy as np
import pytest

from core import method_names
from server.reproduce.methods import (
    METHOD_J0S,
    method_metrics,
    methods_claims,
    methods_table,
    overlay_figure,
    sine_table,
)
from server.sim.columns import sample_columns
from server.sim.config import preset


def test_metrics_of_a_synthetic_run() -> None:
    cfg = preset("case3")
    cols = sample_columns(cfg)
    n = 100
    rows = np.zeros((n, len(cols)))
    c = cols.index
    rows[:, c("t_s")] = np.arange(n) * cfg.control_period_s
    w1 = np.full(n, 50.0)
    w1[10:20] = 53.4  # 10 samples 0.4° above the range
    w1[30:35] = 46.0  # 5 samples 1.0° below it
    rows[:, c("theta_6_deg")] = w1
    rows[:, c("tau_2_Nm")] = 40.0
    rows[:, c("tau_6_Nm")] = 0.5
    rows[:, c("u_2_deg")] = 0.03
    rows[:, c("u_6_deg")] = -0.01
    rows[:, c("e_1_px")] = np.where(np.arange(n) < 50, 4.0, 0.0)
    m = method_metrics(cfg, cols, rows, rms_since_s=50 * cfg.control_period_s - 1e-12)
    assert m["w1_min_deg"] == 46.0 and m["w1_max_deg"] == 53.4
    assert m["w1_max_excursion_deg"] == pytest.approx(1.0)
    assert m["w1_time_outside_s"] == pytest.approx(15 * 0.034)
    assert m["torque_sq_integral"]["s2"] == pytest.approx(1600 * n * 0.034)
    assert m["torque_sq_integral"]["w1"] == pytest.approx(0.25 * n * 0.034)
    assert m["share"]["s2"] == pytest.approx(0.75)
    assert m["final_error_px"] == 0.0
    assert m["rms_error_px"] == 0.0  # e = 0 from sample 50 on
    m_all = method_metrics(cfg, cols, rows)
    assert m_all["rms_error_px"] == pytest.approx(np.sqrt(0.5 * 16.0))


def _runs(excursions: dict[str, tuple[float, float]], rms: tuple[float, float]) -> dict:
    runs: dict = {}
    for name in method_names():
        for J0, x in zip(METHOD_J0S, excursions.get(name, (0.0, 0.0)), strict=True):
            runs[f"methods_{name}_{J0[0]:g}"] = {
                "key": f"methods_{name}_{J0[0]:g}",
                "section": "methods",
                "method": name,
                "J0": list(J0),
                "status": "finished",
                "w1_max_excursion_deg": x,
                "w1_min_deg": 47.0,
                "w1_max_deg": 53.0 + x,
                "final_error_px": 0.01,
                "torque_sq_integral": {
                    "s2": 5.3e4 if name == "adaptive_wpinv" else 5.4e4,
                    "w1": 3.3,
                },
                "share": {"s2": 0.5, "w1": 0.5},
            }
    for ff, r in zip((False, True), rms, strict=True):
        key = "sine_ff" if ff else "sine"
        runs[key] = {"key": key, "section": "sine", "feedforward": ff, "status": "finished"}
        runs[key] |= {"rms_error_px": r, "final_error_px": 1.0, "method": "adaptive_wpinv"}
    return runs


def test_claims_pass_on_the_expected_behaviour_and_fail_otherwise() -> None:
    good = _runs({"adaptive_pinv": (0.0, 5.1), "adaptive_wln": (0.0, 0.2)}, (10.0, 0.3))
    verdicts = {c.id: c.passed for c in methods_claims(good)}
    assert verdicts == {"M1": True, "M2": True, "M3": True, "M4": True, "M5": True, "M6": True}
    bad = _runs(
        {"adaptive_pinv": (0.0, 1.0), "adaptive_gradient_projection": (0.0, 0.8)}, (10.0, 6.0)
    )
    claims = {c.id: c for c in methods_claims(bad)}
    assert not claims["M1"].passed and claims["M1"].value == pytest.approx(0.8)
    assert not claims["M3"].passed and not claims["M4"].passed
    assert claims["M4"].value == pytest.approx(0.6)
    bad["methods_adaptive_wln_-1"]["torque_sq_integral"]["s2"] = 5.2e4
    assert claims["M5"].passed
    assert not {c.id: c for c in methods_claims(bad)}["M5"].passed  # WLN spent less
    bad["methods_adaptive_wln_-10"]["status"] = "failed"
    assert not {c.id: c for c in methods_claims(bad)}["M6"].passed


def test_tables_list_every_method_and_mark_the_oracle() -> None:
    runs = _runs({}, (10.0, 0.3))
    table = "\n".join(methods_table(runs))
    for name in method_names():
        assert f"`{name}`" in table
    assert "`calibrated_ibvs` (oracle)" in table
    assert len(methods_table(runs)) == 2 + 2 * len(method_names())
    assert len(sine_table(runs)) == 4


def test_overlay_figure_writes_a_png(tmp_path: Path) -> None:
    t = np.linspace(0, 10, 50)
    series = [(n, J0, t, 50 + np.sin(t)) for n in method_names() for J0 in METHOD_J0S]
    path = overlay_figure(series, (47.0, 53.0), tmp_path / "w1.png")
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
