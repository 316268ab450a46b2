"""Chan and Dubey's joint-limit criterion and the weights of their weighted least norm."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import ChanDubeyCriterion, JointRangeError, ShapeError
from tests.support.method_cases import StepCase, chan_dubey_weights, step_cases


def test_criterion_is_one_per_joint_in_the_middle_and_infinite_at_a_limit() -> None:
    C = ChanDubeyCriterion([(47.0, 53.0), None, (-10.0, 30.0)])
    assert C.value([50.0, 7.0, 10.0]) == pytest.approx(2.0)
    np.testing.assert_allclose(C.gradient([50.0, 7.0, 10.0]), 0.0)
    assert C.value([53.0, 7.0, 10.0]) == np.inf
    g = C.gradient([53.0, 7.0, -10.0])
    assert g[0] == np.inf and g[1] == 0.0 and g[2] == -np.inf


def test_gradient_is_per_radian_and_matches_finite_differences() -> None:
    C = ChanDubeyCriterion([(47.0, 53.0)])
    h = 1e-6
    fd_per_deg = (C.value([52.0 + h]) - C.value([52.0 - h])) / (2 * h)
    # 36·4/(4·1·25) = 1.44 per deg
    assert fd_per_deg == pytest.approx(1.44, rel=1e-6)
    assert C.gradient([52.0])[0] == pytest.approx(1.44 * 180 / np.pi, rel=1e-6)


def test_weight_grows_only_while_moving_toward_a_limit() -> None:
    C = ChanDubeyCriterion([(47.0, 53.0)], cap=1e4)
    g = C.gradient([52.0])[0]
    assert C.weights([52.0], [51.9])[0] == pytest.approx(1 + g)  # toward 53
    assert C.weights([52.0], [52.0])[0] == pytest.approx(1 + g)  # standing still: Δ = 0
    assert C.weights([52.0], [52.1])[0] == 1.0  # back toward the middle
    assert C.weights([52.0], None)[0] == pytest.approx(1 + g)  # first sample
    # on a limit: capped while pushing on (or still), free to come back
    assert C.weights([53.0], [52.9])[0] == 1e4
    assert C.weights([53.0], [53.0])[0] == 1e4
    assert C.weights([53.5], [53.6])[0] == 1.0
    assert C.weights([52.99999], [52.9])[0] == 1e4  # 1 + |∇H| above the cap


@settings(max_examples=300, deadline=None)
@given(step_cases(), st.data())
def test_weights_match_the_formula(case: StepCase, data: st.DataObject) -> None:
    cap = data.draw(st.sampled_from([10.0, 1e3, 1e6]))
    prev = None
    if data.draw(st.booleans()):
        prev = case.theta + data.draw(st.sampled_from([-0.5, -1e-3, 0.0, 1e-3, 0.5]))
    C = ChanDubeyCriterion(case.ranges, cap=cap)
    w = C.weights(case.theta, prev)
    np.testing.assert_allclose(w, chan_dubey_weights(case.theta, prev, case.ranges, cap))
    assert np.all((w >= 1.0) & (w <= cap))
    np.testing.assert_array_equal(C.matrix(case.theta, prev), np.diag(w))


def test_rejects_bad_input_naming_the_field() -> None:
    with pytest.raises(JointRangeError, match="cap"):
        ChanDubeyCriterion([(0.0, 1.0)], cap=1.0)
    with pytest.raises(JointRangeError, match="min must be < max"):
        ChanDubeyCriterion([(2.0, 1.0)])
    with pytest.raises(ShapeError, match="previous_theta_deg"):
        ChanDubeyCriterion([None, None]).weights([1.0, 2.0], [1.0])
