"""The methods on the PA10 model: the oracle's true Jacobian, checked on the real model."""

import math

import mujoco
import numpy as np
import pytest

from server.sim.camera import image_jacobian_px_per_deg, project_point
from server.sim.plant import Plant

CAMERA = "hand_camera"
TARGET_SITE = "target_marker"


def _fd_jacobian(plant: Plant, joints: list[int], h_deg: float = 1e-4) -> np.ndarray:
    """Central differences of the marker's pinhole projection, (2, n) [px/deg]."""
    m, d = plant.model, plant.data
    q0 = d.qpos.copy()
    cols = []
    for j in joints:
        adr = m.jnt_qposadr[m.joint(("s1", "s2", "s3", "e1", "e2", "w1", "w2")[j - 1]).id]
        uv = []
        for sign in (1.0, -1.0):
            d.qpos[:] = q0
            d.qpos[adr] += sign * math.radians(h_deg)
            mujoco.mj_forward(m, d)
            uv.append(project_point(m, d, CAMERA, d.site(TARGET_SITE).xpos.copy()))
        cols.append((uv[0] - uv[1]) / (2 * h_deg))
    d.qpos[:] = q0
    mujoco.mj_forward(m, d)
    return np.stack(cols, axis=1)


@pytest.mark.parametrize(
    "offset_deg",
    [
        {},
        {2: 4.0, 6: -2.5},
        {2: -6.0, 6: 3.0},
        {1: 5.0, 2: 3.0, 3: -4.0, 4: 6.0, 5: 3.0, 6: 2.0, 7: -8.0},
    ],
)
def test_the_oracles_jacobian_is_the_derivative_of_the_projection(offset_deg: dict) -> None:
    plant = Plant(active_joints=list(range(1, 8)))
    m, d = plant.model, plant.data
    for j, off in offset_deg.items():
        adr = m.jnt_qposadr[m.joint(("s1", "s2", "s3", "e1", "e2", "w1", "w2")[j - 1]).id]
        d.qpos[adr] += math.radians(off)
    mujoco.mj_forward(m, d)
    joints = list(range(1, 8))
    dofs = [plant.joint_dof(j) for j in joints]
    J = image_jacobian_px_per_deg(m, d, CAMERA, TARGET_SITE, dofs)
    fd = _fd_jacobian(plant, joints)
    assert np.abs(J).max() > 1.0  # a real Jacobian [px/deg]
    np.testing.assert_allclose(J, fd, rtol=1e-4, atol=1e-5 * np.abs(fd).max())
    # the paper's two joints at home: both move the feature v up (negative), W1 ≈ 5.9 px/deg
    if not offset_deg:
        v_row = J[1, [1, 5]]
        assert v_row[0] < 0 and v_row[1] < 0
        assert v_row[1] == pytest.approx(-5.9, abs=0.3)


# --- every method closes the loop on the PA10 (projection mode) --------------------------


def _quick(method: str, **overrides: object):
    from server.reproduce.experiment import quick_target
    from server.sim.config import preset

    base: dict[str, object] = {
        "feature_source": "projection",
        "duration_s": 10.0,
        "target": quick_target(),
        "method": method,
        "J0": [[-1.0, -10.0]],
    }
    base.update(overrides)
    return preset("case3", base)


@pytest.fixture(scope="module")
def pa10_runs() -> dict:
    from core import method_names
    from server.sim.run import ServoRun

    return {name: ServoRun(_quick(name), image_every=0).execute() for name in method_names()}


def _col(res, name: str) -> np.ndarray:
    return res.rows[:, res.columns.index(name)]


def test_every_method_closes_the_loop_on_the_pa10(pa10_runs: dict) -> None:
    for name, res in pa10_runs.items():
        assert res.status == "finished", (name, res.reason)
        assert res.summary.final_error_px < 1.0, name
        assert res.summary.method == name
        assert res.summary.oracle == (name == "calibrated_ibvs")

    # from Ĵ(0) = [−1, −10] the plain pseudo-inverse takes W1 far out of 47–53°; the
    # range methods do not
    def excursion(name: str) -> float:
        return pa10_runs[name].summary.joint_ranges["w1"].max_excursion_deg

    assert excursion("adaptive_pinv") > 3.0
    assert excursion("adaptive_gradient_projection") == 0.0
    assert excursion("adaptive_wln") == 0.0
    assert excursion("adaptive_wpinv") < 1.0


def test_the_oracle_uses_the_true_jacobian_and_the_others_their_estimate(
    pa10_runs: dict,
) -> None:
    oracle = pa10_runs["calibrated_ibvs"]
    for j in (2, 6):
        np.testing.assert_array_equal(_col(oracle, f"Jhat_1_{j}"), _col(oracle, f"Jtrue_1_{j}"))
    pinv = pa10_runs["adaptive_pinv"]
    assert _col(pinv, "Jhat_1_2")[0] == -1.0 and _col(pinv, "Jhat_1_6")[0] == -10.0


def test_only_the_oracle_is_handed_the_true_jacobian(monkeypatch: pytest.MonkeyPatch) -> None:
    from core import Method, method_names
    from server.sim.run import ServoRun

    seen: dict[str, list] = {}
    for name in method_names():
        cls = type(__import__("core").make_method(name, _settings_for(name)))
        original = cls.step

        def spy(self: Method, obs, *, true_jacobian=None, _orig=original):  # type: ignore[no-untyped-def]
            seen.setdefault(self.name, []).append((obs, true_jacobian))
            return _orig(self, obs, true_jacobian=true_jacobian)

        monkeypatch.setattr(cls, "step", spy)
        ServoRun(_quick(name, duration_s=0.3), image_every=0).execute()
    for name, calls in seen.items():
        assert calls, name
        for obs, J in calls:
            assert obs.next_target_px is not None  # x_d(k+1) always comes with it
            if name == "calibrated_ibvs":
                assert J is not None and J.shape == (1, 2) and np.all(np.isfinite(J))
            else:
                assert J is None, name


def _settings_for(name: str):
    from server.sim.cycle import method_settings

    return method_settings(_quick(name))


def test_live_changes_follow_the_method() -> None:
    from pydantic import ValidationError

    from server.sim.live import validate_live_change

    pinv = _quick("adaptive_pinv")
    with pytest.raises(ValueError, match="method: cannot be changed while a run is running"):
        validate_live_change(pinv, {"method": "adaptive_wln"})
    with pytest.raises(ValueError, match="alpha: the method 'adaptive_pinv' has no"):
        validate_live_change(pinv, {"alpha": (0.0, 1.0, 0.0)})
    with pytest.raises(ValidationError, match="strict_limits: only the adaptive_wpinv"):
        validate_live_change(pinv, {"strict_limits": True})
    assert validate_live_change(pinv, {"gain": 0.1}).gain == 0.1
    paper = _quick("adaptive_wpinv")
    assert validate_live_change(paper, {"alpha": (0.0, 1.0, 0.0)}).alpha == (0.0, 1.0, 0.0)


def test_feedforward_tracks_a_sine_target_without_lag() -> None:
    from server.sim.config import SineTarget, Target
    from server.sim.run import ServoRun

    sine = Target(schedule=SineTarget(amplitude_px=[20.0], period_s=4.0))

    def rms(ff: bool) -> float:
        cfg = _quick("adaptive_wpinv", target=sine, duration_s=8.0, feedforward=ff)
        res = ServoRun(cfg, image_every=0).execute()
        assert res.status == "finished" and res.summary.feedforward == ff
        e = _col(res, "e_1_px")[_col(res, "t_s") >= 4.0]
        return float(np.sqrt(np.mean(e**2)))

    without, with_ff = rms(False), rms(True)
    assert with_ff < 0.5 * without, (without, with_ff)
