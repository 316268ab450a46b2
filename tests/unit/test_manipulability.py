"""Φ1 = Ĵ⁺Ĵ, eq. (8)."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core import ManipulabilityPotential


@settings(max_examples=100, deadline=None)
@given(
    arrays(np.float64, (1, 2), elements=st.floats(-20, 20, width=64)).filter(
        lambda J: np.linalg.norm(J) > 1e-3
    )
)
def test_phi1_is_the_row_space_projector(J: np.ndarray) -> None:
    P = ManipulabilityPotential().matrix(J)
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    np.testing.assert_allclose(P @ P, P, atol=1e-9)
    np.testing.assert_allclose(P @ J.T, J.T, atol=1e-9)
    assert np.linalg.matrix_rank(P, tol=1e-8) == 1
    eig = np.linalg.eigvalsh(P)
    np.testing.assert_allclose(eig, [0.0, 1.0], atol=1e-9)
