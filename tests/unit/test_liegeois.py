"""Liégeois's joint-range criterion H(θ) and its gradient."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import JointRangeError, LiegeoisCriterion, ShapeError
from tests.support.method_cases import StepCase, liegeois_gradient, step_cases


def test_zero_in_the_middle_and_one_over_n_per_joint_at_a_limit() -> None:
    H = LiegeoisCriterion([None, (47.0, 53.0), (-10.0, 30.0)])
    assert H.value([5.0, 50.0, 10.0]) == 0.0
    np.testing.assert_array_equal(H.gradient([5.0, 50.0, 10.0]), [0.0, 0.0, 0.0])
    assert H.value([123.0, 53.0, 10.0]) == pytest.approx(1 / 3)
    assert H.value([0.0, 47.0, -10.0]) == pytest.approx(2 / 3)
    # ∂H/∂θ = (2/n)(θ − a)/(θmax − a)²: at W1 = 53, (2/3)·3/9 per deg
    assert H.gradient([0.0, 53.0, 10.0])[1] == pytest.approx(2 / 9)


@settings(max_examples=200, deadline=None)
@given(step_cases())
def test_gradient_matches_the_formula_and_finite_differences(case: StepCase) -> None:
    H = LiegeoisCriterion(case.ranges)
    g = H.gradient(case.theta)
    np.testing.assert_allclose(g, liegeois_gradient(case.theta, case.ranges), rtol=1e-12)
    assert np.all(np.isfinite(g))  # also on and beyond a limit
    h = 1e-4
    for i in range(case.n):
        d = np.zeros(case.n)
        d[i] = h
        fd = (H.value(case.theta + d) - H.value(case.theta - d)) / (2 * h)
        assert fd == pytest.approx(g[i], rel=1e-6, abs=1e-9)


@given(st.floats(-50, 50), st.floats(0.5, 40))
def test_descending_the_gradient_moves_toward_the_middle(theta: float, half: float) -> None:
    H = LiegeoisCriterion([(-half, half)])
    step = theta - 0.1 * half**2 * H.gradient([theta])[0]
    assert abs(step) <= abs(theta)


def test_rejects_bad_input_naming_the_field() -> None:
    with pytest.raises(JointRangeError, match="min must be < max"):
        LiegeoisCriterion([(5.0, 5.0)])
    with pytest.raises(ShapeError, match="theta_deg"):
        LiegeoisCriterion([None, None]).gradient([1.0])
