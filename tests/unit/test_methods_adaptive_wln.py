"""adaptive_wln: Chan–Dubey weighted least norm over Ĵ."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.support.method_cases import (
    StepCase,
    chan_dubey_weights,
    close,
    method_for,
    observation,
    step_cases,
    weighted_least_norm,
)


@settings(max_examples=300, deadline=None)
@given(step_cases(), st.sampled_from([10.0, 1e3, 1e6]))
def test_first_step_is_the_weighted_least_norm_solution(case: StepCase, cap: float) -> None:
    rec = method_for("adaptive_wln", case, wln_cap=cap).step(observation(case))
    w = chan_dubey_weights(case.theta, None, case.ranges, cap)
    np.testing.assert_allclose(np.diag(rec.phi), w)
    close(rec.u_deg, weighted_least_norm(case.J, w, case.v))


@settings(max_examples=200, deadline=None)
@given(step_cases(), st.sampled_from([-0.3, -1e-3, 0.0, 1e-3, 0.3]))
def test_weights_follow_the_measured_motion(case: StepCase, moved: float) -> None:
    method = method_for("adaptive_wln", case, feedforward=True)
    method.step(observation(case))
    theta1 = case.theta + moved
    rec = method.step(observation(case, theta=theta1))
    w = chan_dubey_weights(theta1, case.theta, case.ranges, 1e6)
    np.testing.assert_allclose(np.diag(rec.phi), w)
    # the second step solves with the updated estimate (unless one update made it
    # near-singular, where the damping of J# rightly departs from the exact inverse)
    sv = np.linalg.svd(rec.jhat / np.sqrt(w), compute_uv=False)
    if sv.min() > 1e-3 * sv.max() and sv.min() > 1e-4:
        close(rec.u_deg, weighted_least_norm(rec.jhat, w, case.v + case.xd_next - case.xd))


def test_a_joint_at_its_limit_moving_on_is_frozen_and_the_other_takes_the_task() -> None:
    case = StepCase(
        J=np.array([[-10.0, -5.0]]),
        ranges=[None, (47.0, 53.0)],
        theta=np.array([30.0, 53.0]),
        x=np.array([120.0]),
        xd=np.array([100.0]),
        xd_next=np.array([100.0]),
        gain=0.05,
        rank_deficient=False,
    )
    rec = method_for("adaptive_wln", case).step(observation(case))
    assert rec.phi[1, 1] == 1e6
    assert abs(rec.u_deg[1]) < 1e-6 * abs(rec.u_deg[0])
    np.testing.assert_allclose(case.J @ rec.u_deg, case.v)
