"""adaptive_gradient_projection: u = Ĵ⁺(−K e) − k_H (I − Ĵ⁺Ĵ) ∇H (Liégeois 1977)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tests.support.method_cases import (
    StepCase,
    close,
    least_norm_matrix,
    liegeois_gradient,
    method_for,
    observation,
    step_cases,
)


@settings(max_examples=300, deadline=None)
@given(step_cases(), st.floats(0.0, 10.0))
def test_step_is_the_task_plus_the_projected_descent(case: StepCase, k_H: float) -> None:
    method = method_for("adaptive_gradient_projection", case, k_H_deg2=k_H)
    rec = method.step(observation(case))
    Jp = least_norm_matrix(case.J)
    N = np.eye(case.n) - Jp @ case.J
    u_null = -k_H * N @ liegeois_gradient(case.theta, case.ranges)
    assert rec.u_null_deg is not None
    close(rec.u_null_deg, u_null)
    close(rec.u_deg, Jp @ case.v + u_null)
    # the null-space part leaves the feature unchanged to first order
    close(case.J @ rec.u_null_deg, np.zeros(case.m))


@settings(max_examples=100, deadline=None)
@given(step_cases())
def test_feedforward_goes_through_the_task_term_only(case: StepCase) -> None:
    method = method_for("adaptive_gradient_projection", case, feedforward=True, k_H_deg2=1.0)
    rec = method.step(observation(case))
    Jp = least_norm_matrix(case.J)
    u_null = -(np.eye(case.n) - Jp @ case.J) @ liegeois_gradient(case.theta, case.ranges)
    close(rec.u_deg, Jp @ (case.v + case.xd_next - case.xd) + u_null)


def test_the_null_motion_pulls_a_joint_at_its_limit_back_toward_the_middle() -> None:
    case = StepCase(
        J=np.array([[-10.0, -5.0]]),
        ranges=[None, (47.0, 53.0)],
        theta=np.array([30.0, 53.0]),
        x=np.array([100.0]),
        xd=np.array([100.0]),
        xd_next=np.array([100.0]),
        gain=0.05,
        rank_deficient=False,
    )
    rec = method_for("adaptive_gradient_projection", case, k_H_deg2=1.0).step(observation(case))
    assert rec.u_deg[1] < 0  # W1 moves down from 53
    assert float((case.J @ rec.u_deg)[0]) == pytest.approx(0.0, abs=1e-12)  # S2 compensates
    # no range, no null motion: the plain pseudo-inverse
    plain = method_for("adaptive_gradient_projection", case, k_H_deg2=0.0).step(observation(case))
    np.testing.assert_allclose(plain.u_deg, [0.0, 0.0])
