"""The control law, eq. (7), and the paper's three cases on a planar model.

The cases: docs/METHOD.md §The experiment.
"""

import dataclasses
import subprocess
import sys

import numpy as np
import pytest

from core import (
    InvalidParameterError,
    JacobianEstimator,
    NonFiniteError,
    NumericalError,
    Observation,
    ServoController,
    ShapeError,
    StepRecord,
)
from tests.support.planar_model import planar_observation as obs
from tests.support.planar_model import run_case

CASE1 = (1.0, 0.0, 0.0)
CASE2 = (0.0, 0.0, 1.0)
CASE3 = (0.0, 2.0e-5, 1.0)


def controller(**kw: object) -> ServoController:
    est = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
    return ServoController(est, joint_ranges_deg=[None, (47.0, 53.0)], **kw)  # type: ignore[arg-type]


def test_first_step_is_minus_jsharp_k_e_and_record_is_complete() -> None:
    ctl = controller(gain=0.05, alpha=CASE1)
    rec = ctl.step(obs(110.0))
    J = np.array([[-10.0, -1.0]])
    expected = -np.linalg.pinv(J) @ (0.05 * np.array([10.0]))
    np.testing.assert_allclose(rec.u_deg, expected, rtol=1e-6)
    np.testing.assert_allclose(rec.e_px, [10.0])
    np.testing.assert_array_equal(rec.jhat, J)
    assert rec.phi.shape == (2, 2) and rec.j_pinv.shape == (2, 1)
    np.testing.assert_allclose(rec.jhat @ rec.j_pinv, [[1.0]], atol=1e-9)
    assert rec.k == 0 and rec.limit_scale == 1.0
    with pytest.raises(ValueError):
        rec.u_deg[0] = 0.0  # records are read-only
    with pytest.raises(dataclasses.FrozenInstanceError):
        rec.k = 3  # type: ignore[misc]


def test_second_step_uses_the_updated_estimate() -> None:
    ctl = controller(gain=0.05)
    r0 = ctl.step(obs(110.0))
    r1 = ctl.step(obs(109.0))
    est = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
    expected = est.update(np.array([-1.0]), r0.u_deg)
    np.testing.assert_allclose(r1.jhat, expected)
    assert r1.k == 1


def test_a_replaced_command_is_what_the_next_update_learns_from() -> None:
    ctl = controller(gain=0.05)
    with pytest.raises(InvalidParameterError, match="u_deg"):
        ctl.replace_last_command([0.0, 0.0])
    ctl.step(obs(110.0))
    sent = np.array([-0.01, -0.001])  # e.g. clipped by a velocity limit
    ctl.replace_last_command(sent)
    r1 = ctl.step(obs(109.0))
    est = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
    np.testing.assert_allclose(r1.jhat, est.update(np.array([-1.0]), sent))


def test_matrix_gain_equals_scalar_gain() -> None:
    a = controller(gain=0.05).step(obs(110.0)).u_deg
    b = controller(gain=np.array([[0.05]])).step(obs(110.0)).u_deg
    np.testing.assert_allclose(a, b)


def test_live_changes_are_validated_and_keep_old_values_on_error() -> None:
    ctl = controller(gain=0.05, alpha=CASE1)
    with pytest.raises(InvalidParameterError, match="gain"):
        ctl.set_gain(0.0)
    with pytest.raises(ValueError, match="gain"):
        ctl.set_gain(float("nan"))
    with pytest.raises(InvalidParameterError, match="gain"):
        ctl.set_gain(np.array([[-1.0]]))
    with pytest.raises(InvalidParameterError, match="alpha"):
        ctl.set_alpha((0.0, -1.0, 0.0))
    np.testing.assert_allclose(ctl.gain, [[0.05]])
    np.testing.assert_allclose(ctl.alpha, CASE1)
    ctl.set_gain(0.1)
    ctl.set_alpha(CASE2)
    np.testing.assert_allclose(ctl.gain, [[0.1]])
    np.testing.assert_allclose(ctl.alpha, CASE2)


def test_malformed_observation_is_rejected_and_state_unchanged() -> None:
    ctl = controller()
    with pytest.raises(NonFiniteError, match="features_px"):
        ctl.step(obs(float("nan")))
    with pytest.raises(ShapeError, match="theta_deg"):
        ctl.step(Observation(np.array([1.0]), np.array([0.0]), np.zeros(3), np.zeros(2), 0.034))
    with pytest.raises(ValueError, match="period_s"):
        ctl.step(dataclasses.replace(obs(110.0), period_s=-1.0))
    assert ctl.step(obs(110.0)).k == 0


def test_runaway_command_raises_numerical_error() -> None:
    est = JacobianEstimator(np.array([[-1e-9, 1e-9]]), rho=0.5)
    ctl = ServoController(est, gain=0.05, max_step_deg=10.0)
    with pytest.raises(NumericalError, match="u_deg"):
        ctl.step(obs(1e6, 0.0))


def test_strict_limits_never_cross_a_limit() -> None:
    ctl = controller(gain=0.5, alpha=CASE2, strict_limits=True)
    theta = np.array([30.0, 52.5])
    rec = ctl.step(obs(300.0, 100.0, tuple(theta)))  # type: ignore[arg-type]
    assert theta[1] + rec.u_deg[1] <= 53.0 + 1e-12
    assert rec.clamped == (1,)
    # with one feature and one joint clamped, S2 alone can still meet the task
    assert rec.limit_scale == 1.0


def test_rejects_bad_constructor_arguments() -> None:
    with pytest.raises(InvalidParameterError, match="gain"):
        controller(gain=-0.05)
    with pytest.raises(ShapeError, match="joint_ranges_deg"):
        ServoController(JacobianEstimator(np.ones((1, 2))), joint_ranges_deg=[None])


# --- the paper's experiment on the planar model ---------------------------------------


@pytest.fixture(scope="module")
def cases() -> dict[str, object]:
    return {
        "case1": run_case(CASE1, (-10.0, -1.0)),
        "case1_flipped": run_case(CASE1, (-1.0, -10.0)),
        "case2": run_case(CASE2, (-10.0, -1.0)),
        "case2_flipped": run_case(CASE2, (-1.0, -10.0)),
        "case3": run_case(CASE3, (-10.0, -1.0)),
    }


def test_every_case_converges(cases: dict) -> None:
    for name, r in cases.items():
        # settled at the end of each target segment
        seg = len(r.e_px) // 3
        for s in range(3):
            assert abs(r.e_px[(s + 1) * seg - 1]) < 0.5, name


def test_case1_goes_to_joint2_and_depends_on_j0(cases: dict) -> None:
    assert cases["case1"].share()[0] > 0.85
    assert cases["case1_flipped"].share()[1] > 0.85


def test_case1_keeps_the_direction_of_j0(cases: dict) -> None:
    jhat = cases["case1"].jhat
    np.testing.assert_allclose(jhat[:, 0] / jhat[:, 1], 10.0, rtol=1e-6)


def test_case2_goes_to_joint6_whatever_j0(cases: dict) -> None:
    assert cases["case2"].share()[1] > 0.95
    assert cases["case2_flipped"].share()[1] > 0.95


def test_case3_keeps_joint6_near_its_range_and_hands_over_to_joint2(cases: dict) -> None:
    r = cases["case3"]
    w1 = r.theta_deg[:, 1]
    assert w1.min() > 46.0 and w1.max() < 54.0
    # both joints carry a real part of the task
    share = r.share()
    assert share[0] > 0.25 and share[1] > 0.25
    # near the middle W1 takes the motion; near a limit S2 does
    mid = np.abs(r.theta_deg[:-1, 1] - 50.0) < 2.0
    edge = np.abs(r.theta_deg[:-1, 1] - 50.0) > 2.9
    u = np.abs(r.u_deg)
    assert u[mid, 1].sum() > 3 * u[mid, 0].sum()
    assert u[edge, 0].sum() > 3 * u[edge, 1].sum()


def test_case3_strict_limits_stays_inside_and_still_converges() -> None:
    r = run_case(CASE3, (-10.0, -1.0), strict_limits=True)
    w1 = r.theta_deg[:, 1]
    assert w1.min() >= 47.0 - 1e-9 and w1.max() <= 53.0 + 1e-9
    seg = len(r.e_px) // 3
    for s in range(3):
        assert abs(r.e_px[(s + 1) * seg - 1]) < 0.5
    assert r.share()[0] > 0.4  # S2 took over at the limits


def test_strict_limits_hands_the_blocked_joint_task_to_the_other() -> None:
    ctl = controller(gain=0.5, alpha=CASE2, strict_limits=True)
    rec = ctl.step(obs(300.0, 100.0, (30.0, 52.9)))
    assert rec.clamped == (1,)
    assert rec.u_deg[1] == pytest.approx(0.1)
    # the task is still met exactly: Ĵ u = −K e
    assert float((rec.jhat @ rec.u_deg)[0]) == pytest.approx(-0.5 * 200.0)
    assert rec.limit_scale == 1.0


def test_strict_limits_let_a_joint_outside_its_range_move_back_unchanged() -> None:
    est = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
    free = ServoController(est, gain=0.05, alpha=CASE1, joint_ranges_deg=[None, (55.0, 60.0)])
    est2 = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
    strict = ServoController(
        est2, gain=0.05, alpha=CASE1, joint_ranges_deg=[None, (55.0, 60.0)], strict_limits=True
    )
    # θ6 = 50 is below the range; the task moves it up (back toward the range)
    a = free.step(obs(110.0, 100.0, (30.0, 50.0))).u_deg
    b = strict.step(obs(110.0, 100.0, (30.0, 50.0)))
    assert a[1] > 0
    np.testing.assert_allclose(b.u_deg, a)
    assert b.clamped == ()
    # pushing further out instead: held, and S2 takes the whole task
    c = strict.step(obs(90.0, 100.0, (30.0, 50.0)))
    assert c.u_deg[1] == 0.0 and c.clamped == (1,)
    assert float((c.jhat @ c.u_deg)[0]) == pytest.approx(0.05 * 10.0)


def test_importing_core_loads_no_simulator_or_web_stack() -> None:
    code = (
        "import sys, core; bad = [m for m in ('mujoco', 'viser', 'fastapi', 'cv2', 'server')"
        " if m in sys.modules]; print(','.join(bad)); sys.exit(1 if bad else 0)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert out.returncode == 0, out.stdout + out.stderr


@pytest.mark.parametrize("alpha", [CASE2, CASE1], ids=["diagonal-phi", "full-phi"])
@pytest.mark.parametrize("bad", [float("nan"), float("inf")])
@pytest.mark.parametrize("part", ["phi2", "phi3"])
def test_a_non_finite_weight_is_named_not_an_overflow(
    monkeypatch: pytest.MonkeyPatch, alpha: tuple[float, float, float], bad: float, part: str
) -> None:
    # a NaN weight must not pass for an overflow of Ĵ Φ^(-1/2), an infinite one must not
    # silently lock its joint: the step fails, naming the matrix
    ctl = controller(gain=0.05, alpha=alpha)
    potential = ctl.joint_range if part == "phi2" else ctl.torque
    weights = potential._weights if part == "phi2" else potential.weights

    def poisoned(*args: object) -> np.ndarray:
        w = np.array(weights(*args))  # type: ignore[operator]
        w[1] = bad
        return w

    listed = potential._weights_list  # the same weights as lists (the one-row path)

    def poisoned_list(*args: object) -> list[float]:
        w = list(listed(*args))  # type: ignore[operator]
        w[1] = bad
        return w

    monkeypatch.setattr(potential, "_weights" if part == "phi2" else "weights", poisoned)
    monkeypatch.setattr(potential, "_weights_list", poisoned_list)
    with pytest.raises(NonFiniteError, match=f"^{part}: must be finite") as info:
        ctl.step(obs(110.0))
    assert type(info.value) is NonFiniteError  # not a NumericalError ("overflows")


@pytest.mark.parametrize("feedforward", [False, True])
@pytest.mark.parametrize("alpha", [CASE2, CASE3])
def test_the_one_row_path_gives_the_array_paths_records(
    monkeypatch: pytest.MonkeyPatch, alpha: tuple[float, float, float], feedforward: bool
) -> None:
    # one feature row takes the step in Python floats: every field as the array path's
    # (bit for bit here; the golden runs allow 1e-12), every array read-only, same state
    def run() -> list[StepRecord]:
        ctl = controller(gain=0.3, alpha=alpha, feedforward=feedforward)
        J = np.array([[-8.0, -2.0]])
        theta, x, recs = np.array([30.0, 50.0]), 110.0, []
        for k in range(40):
            xd = 100.0 + 5.0 * np.sin(0.2 * k)
            o = Observation(
                features_px=np.array([x]),
                target_px=np.array([xd]),
                theta_deg=theta.copy(),
                tau_Nm=10.0 * np.cos(np.radians(theta)),
                period_s=0.034,
                next_target_px=np.array([100.0 + 5.0 * np.sin(0.2 * (k + 1))]),
            )
            rec = ctl.step(o)
            recs.append(rec)
            theta = theta + rec.u_deg
            x = x + float((J @ rec.u_deg)[0])
        assert ctl.estimator.J.tolist() == recs[-1].jhat.tolist()
        return recs

    fast = run()
    monkeypatch.setattr(ServoController, "_step_one_row", lambda self, obs: None)
    slow = run()
    for a, b in zip(fast, slow, strict=True):
        for field in dataclasses.fields(StepRecord):
            va, vb = getattr(a, field.name), getattr(b, field.name)
            if isinstance(va, np.ndarray):
                assert va.shape == vb.shape and not va.flags.writeable, field.name
                np.testing.assert_allclose(va, vb, rtol=1e-12, atol=1e-12, err_msg=field.name)
            else:
                assert va == vb, field.name
