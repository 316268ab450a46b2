"""calibrated_ibvs: u = J⁺(−K e) with the true Jacobian handed in (an oracle)."""

import numpy as np
from hypothesis import given, settings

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
def test_step_uses_the_true_jacobian_not_j0(case: StepCase) -> None:
    wrong = StepCase(**{**case.__dict__, "J": np.ones_like(case.J)})
    method = method_for("calibrated_ibvs", wrong, feedforward=True)
    rec = method.step(observation(case), true_jacobian=case.J)
    assert rec.oracle
    np.testing.assert_array_equal(rec.jhat, case.J)
    close(rec.u_deg, weighted_least_norm(case.J, np.ones(case.n), case.v + case.xd_next - case.xd))
    # every step uses the J it is handed: nothing is estimated
    J2 = 2.0 * case.J
    rec2 = method.step(observation(case), true_jacobian=J2)
    np.testing.assert_array_equal(rec2.jhat, J2)
