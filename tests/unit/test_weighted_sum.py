"""Φ = α1Φ1 + α2Φ2 + α3Φ3 + εI, eq. (13)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from core import (
    InvalidParameterError,
    JointRangePotential,
    ManipulabilityPotential,
    TorquePotential,
    WeightedPotential,
)

alphas = st.tuples(*(st.floats(0, 10, width=64) for _ in range(3)))


@settings(max_examples=150, deadline=None)
@given(
    alphas,
    st.floats(-20, 20).filter(lambda v: abs(v) > 1e-2),
    st.floats(-20, 20),
    st.floats(40, 60),
    st.floats(-1, 1),
)
def test_sum_is_symmetric_positive_definite(
    alpha: tuple[float, float, float], j1: float, j2: float, theta: float, u: float
) -> None:
    J = np.array([[j1, j2]])
    torque = TorquePotential(2)
    torque.accumulate([40.0, 0.3], 0.034)
    parts = (
        ManipulabilityPotential().matrix(J),
        JointRangePotential([None, (47.0, 53.0)]).matrix([30.0, theta], [0.0, u]),
        torque.matrix(),
    )
    Phi = WeightedPotential(alpha, epsilon=1e-9).matrix(*parts)
    np.testing.assert_allclose(Phi, Phi.T)
    assert np.linalg.eigvalsh(Phi).min() > 0
    expected = sum(a * p for a, p in zip(alpha, parts, strict=True)) + 1e-9 * np.eye(2)
    np.testing.assert_allclose(Phi, expected, rtol=1e-12, atol=1e-15)


def test_rejects_negative_alpha_and_epsilon() -> None:
    with pytest.raises(InvalidParameterError, match="alpha"):
        WeightedPotential((1.0, -1e-5, 0.0))
    with pytest.raises(ValueError, match="alpha"):
        WeightedPotential((1.0, float("nan"), 0.0))
    with pytest.raises(ValueError, match="alpha"):
        WeightedPotential((1.0, 0.0))
    with pytest.raises(ValueError, match="epsilon"):
        WeightedPotential((1.0, 0.0, 0.0), epsilon=0.0)
    base = WeightedPotential((1.0, 0.0, 0.0))
    with pytest.raises(InvalidParameterError, match="alpha"):
        base.with_alpha((0.0, -1.0, 0.0))
    np.testing.assert_array_equal(base.alpha, [1.0, 0.0, 0.0])
