"""adaptive_pinv: u = Ĵ⁺(−K e), the paper's estimator with Φ = I."""

import numpy as np
from hypothesis import assume, given, settings

from core import JacobianEstimator
from tests.support.method_cases import (
    StepCase,
    close,
    method_for,
    observation,
    step_cases,
    weighted_least_norm,
)


@settings(max_examples=300, deadline=None)
@given(step_cases())
def test_step_is_the_least_norm_solution(case: StepCase) -> None:
    # full rank: Ĵᵀ(ĴĴᵀ)⁻¹(−K e); rank deficient: the least-norm least-squares solution
    rec = method_for("adaptive_pinv", case).step(observation(case))
    close(rec.u_deg, weighted_least_norm(case.J, np.ones(case.n), case.v))
    np.testing.assert_array_equal(rec.phi, np.eye(case.n))
    if not case.rank_deficient:
        close(case.J @ rec.u_deg, case.v)  # the task is met exactly


@settings(max_examples=200, deadline=None)
@given(step_cases())
def test_feedforward_adds_the_target_change(case: StepCase) -> None:
    rec = method_for("adaptive_pinv", case, feedforward=True).step(observation(case))
    dxd = case.xd_next - case.xd
    close(rec.u_deg, weighted_least_norm(case.J, np.ones(case.n), case.v + dxd))
    assert rec.u_ff_deg is not None
    close(rec.u_ff_deg, weighted_least_norm(case.J, np.ones(case.n), dxd))


@settings(max_examples=100, deadline=None)
@given(step_cases())
def test_second_step_uses_the_estimate_of_eq3(case: StepCase) -> None:
    method = method_for("adaptive_pinv", case)
    r0 = method.step(observation(case))
    moved = StepCase(**{**case.__dict__, "x": case.x + 1.0})
    r1 = method.step(observation(moved))
    est = JacobianEstimator(case.J, rho=0.5)
    J1 = est.update(np.ones(case.m), r0.u_deg)
    close(r1.jhat, J1)
    # One update can leave Ĵ arbitrarily ill-conditioned; where a singular value lies between
    # the method's rank cut (1e-12 of the largest) and the reference's (1e-5), the two least-norm
    # answers legitimately differ, so compare only where the rank is unambiguous.
    s = np.linalg.svd(J1, compute_uv=False)
    rel = s / s[0] if s.size and s[0] > 0 else np.zeros_like(s)
    assume(bool(np.all((rel > 1e-4) | (rel < 1e-13))))
    close(r1.u_deg, weighted_least_norm(J1, np.ones(case.n), moved.v))
