"""adaptive_wpinv: the paper's ServoController behind the Method interface, numbers unchanged."""

import numpy as np
import pytest
from hypothesis import given, settings

from core import JacobianEstimator, MethodSettings, Observation, ServoController, make_method
from tests.support.method_cases import StepCase, close, method_for, observation, step_cases
from tests.support.planar_model import run_case, run_method

CASE3 = (0.0, 2.0e-5, 1.0)


def test_closed_loop_is_bit_identical_to_the_servo_controller() -> None:
    for strict in (False, True):
        direct = run_case(CASE3, strict_limits=strict, steps=600)
        method = make_method(
            "adaptive_wpinv",
            MethodSettings(
                J0=np.array([[-10.0, -1.0]]),
                alpha=CASE3,
                joint_ranges_deg=[None, (47.0, 53.0)],
                strict_limits=strict,
            ),
        )
        via = run_method(method, steps=600)
        np.testing.assert_array_equal(via.u_deg, direct.u_deg)
        np.testing.assert_array_equal(via.jhat, direct.jhat)


@settings(max_examples=200, deadline=None)
@given(step_cases())
def test_feedforward_adds_jsharp_times_the_target_change(case: StepCase) -> None:
    alpha = (0.0, 1e-3, 1.0)
    plain = method_for("adaptive_wpinv", case, alpha=alpha).step(observation(case))
    ff = method_for("adaptive_wpinv", case, alpha=alpha, feedforward=True).step(observation(case))
    np.testing.assert_array_equal(ff.j_pinv, plain.j_pinv)
    assert ff.u_ff_deg is not None and plain.u_ff_deg is None
    close(ff.u_ff_deg, plain.j_pinv @ (case.xd_next - case.xd))
    close(ff.u_deg, plain.u_deg + ff.u_ff_deg)


def test_feedforward_off_ignores_the_next_target() -> None:
    def ctl(ff: bool) -> ServoController:
        est = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=0.5)
        return ServoController(est, joint_ranges_deg=[None, (47.0, 53.0)], feedforward=ff)

    base = dict(
        features_px=np.array([110.0]),
        target_px=np.array([100.0]),
        theta_deg=np.array([30.0, 50.0]),
        tau_Nm=np.array([40.0, 0.5]),
        period_s=0.034,
    )
    a = ctl(False).step(Observation(**base))  # type: ignore[arg-type]
    b = ctl(False).step(Observation(**base, next_target_px=np.array([150.0])))  # type: ignore[arg-type]
    np.testing.assert_array_equal(a.u_deg, b.u_deg)
    c = ctl(True).step(Observation(**base, next_target_px=np.array([100.0])))  # type: ignore[arg-type]
    np.testing.assert_array_equal(a.u_deg, c.u_deg)  # a still target: nothing added
    assert c.u_ff_deg is not None
    np.testing.assert_array_equal(c.u_ff_deg, [0.0, 0.0])
    assert a.method == "adaptive_wpinv" and not a.oracle


def test_strict_limits_and_alpha_reach_the_controller() -> None:
    method = make_method(
        "adaptive_wpinv",
        MethodSettings(J0=np.array([[-10.0, -1.0]]), joint_ranges_deg=[None, (47.0, 53.0)]),
    )
    method.set_alpha((0.0, 0.0, 1.0))
    method.set_gain(0.5)
    method.strict_limits = True
    rec = method.step(
        Observation(
            np.array([300.0]), np.array([100.0]), np.array([30.0, 52.9]), np.zeros(2), 0.034
        )
    )
    assert rec.phi1 is not None and rec.clamped == (1,)
    assert rec.u_deg[1] == pytest.approx(0.1)
