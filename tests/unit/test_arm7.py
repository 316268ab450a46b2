"""The 7-joint presets: marker points as features, Ĵ(0) by exploration, camera faults."""

import numpy as np
import pytest

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)

# isort: split
from server.sim.columns import FEATURE_STATUS_CODES, SampleTable
from server.sim.config import PRESETS, preset
from server.sim.run import ServoRun
from server.sim.types import RunResult, RunStatus

ARM7 = ("arm7_point", "arm7_pose", "arm7_limits")


def _run(name: str, **overrides: object) -> RunResult:
    return ServoRun(preset(name, overrides)).execute()


@pytest.mark.parametrize("source", ["projection", "vision"])
@pytest.mark.parametrize("name", ARM7)
def test_each_preset_runs_short(name: str, source: str) -> None:
    cfg = PRESETS[name][1]
    assert cfg.J0 is None and cfg.J0_init.kind == "explore"
    result = _run(name, feature_source=source, duration_s=2.0)
    assert result.status == RunStatus.FINISHED, result.reason
    s = result.summary
    n, m = len(cfg.active_joints), len(cfg.features)
    assert s.explore_cycles >= 2 * n
    assert s.J0_measured is not None and np.asarray(s.J0_measured).shape == (m, n)
    assert set(s.final_abs_error_px) == set(cfg.features)
    assert set(s.rms_tau_Nm) == set(cfg.active_joint_names)
    assert s.cycles_per_wall_s is not None and s.cycles_per_wall_s > 0
    if source == "vision":
        assert s.rms_track_err_px is not None and s.rms_track_err_px < 0.5


def test_explored_jacobian_matches_the_true_one_at_the_start() -> None:
    result = _run("arm7_pose", feature_source="projection", duration_s=1.2)
    t = SampleTable(result.columns, result.rows)
    J0 = np.asarray(result.summary.J0_measured)
    k = result.summary.explore_cycles  # the first servo cycle
    jtrue = np.array([[t.jtrue(i, j)[0] for j in range(1, 8)] for i in range(1, 7)])
    assert np.abs(J0 - jtrue).max() < 0.02 * np.abs(jtrue).max()  # within 2 %
    jhat_k = np.array([[t.jhat(i, j)[k] for j in range(1, 8)] for i in range(1, 7)])
    np.testing.assert_allclose(jhat_k, J0)  # servoing starts from the measured Ĵ(0)


def test_twenty_percent_drops_and_an_occlusion_still_converge() -> None:
    faults = {
        "drop_probability": 0.2,
        "occlusions": [{"t_start_s": 2.0, "t_end_s": 3.0}],
        "lost_timeout_s": 1.5,
    }
    result = _run("arm7_point", feature_source="projection", camera_faults=faults, seed=4)
    assert result.status == RunStatus.FINISHED, result.reason
    s = result.summary
    assert max(s.final_abs_error_px.values()) <= 1.0
    assert s.occluded_cycles > 0 and s.dropped_cycles > 0.1 * s.n_samples
    t = SampleTable(result.columns, result.rows)
    status = t["feature_status"]
    jhat = t.block([f"Jhat_{i}_{j}" for i in (1, 2) for j in range(1, 8)])
    u = t.block([f"u_{j}_deg" for j in range(1, 8)])
    servo = np.arange(t.n) >= s.explore_cycles + 1
    gap = servo & (status != FEATURE_STATUS_CODES["ok"])
    assert gap.sum() > 30
    for k in np.flatnonzero(gap):  # no Ĵ update and no motion while a feature is missing
        np.testing.assert_array_equal(jhat[k], jhat[k - 1])
        assert not u[k].any()
    occluded = (t["t_s"] >= 2.0) & (t["t_s"] < 3.0 - 1e-9)
    assert np.all(status[occluded] != FEATURE_STATUS_CODES["ok"])


def test_a_missing_feature_ends_the_run_after_the_timeout() -> None:
    faults = {"occlusions": [{"t_start_s": 1.0, "t_end_s": 5.0}], "lost_timeout_s": 0.5}
    result = _run("arm7_point", feature_source="projection", camera_faults=faults)
    assert result.status == RunStatus.FAILED
    assert result.reason is not None and "marker occluded" in result.reason
    assert "timeout 0.5 s" in result.reason
    t_end = SampleTable(result.columns, result.rows)["t_s"][-1]
    assert 1.45 <= t_end <= 1.55  # 0.5 s after the occlusion began


def test_phi2_keeps_w2_in_range_and_phi3_alone_does_not() -> None:
    with_phi2 = _run("arm7_limits", feature_source="projection")
    without = _run("arm7_limits", feature_source="projection", alpha=[0.0, 0.0, 1.0])
    for r in (with_phi2, without):
        assert r.status == RunStatus.FINISHED, r.reason
        assert max(r.summary.final_abs_error_px.values()) <= 1.0
    assert all(u.max_excursion_deg == 0.0 for u in with_phi2.summary.joint_ranges.values())
    assert without.summary.joint_ranges["w2"].max_excursion_deg > 2.0


def test_the_seven_joint_case2_run_finishes_in_vision_mode() -> None:
    """CASE 2 on all seven joints with u and v: W2 rolls the camera, ArUco follows."""
    result = _run(
        "case2",
        active_joints=[1, 2, 3, 4, 5, 6, 7],
        features=["u", "v"],
        J0=[[10, -10, 6, -6, 3, -1.5, 0], [0, -12, 10, -7, -5, -6, 1.8]],
        joint_ranges_deg={},
        target={"schedule": {"kind": "constant", "offset_px": [-30.0, 20.0]}},
        duration_s=8.0,
    )
    assert result.status == RunStatus.FINISHED, result.reason
    assert max(result.summary.final_abs_error_px.values()) <= 1.0
    assert result.summary.measured_motion_share["w2"] is not None
