"""Φ3, eqs. (11)–(12): accumulated ∫τ² dt, normalised."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core import NonFiniteError, TorquePotential


def test_accumulates_tau_squared_times_dt() -> None:
    pot = TorquePotential(2, eps3=1e-6)
    pot.accumulate([40.0, 0.5], 0.034)
    pot.accumulate([-40.0, 0.5], 0.034)
    np.testing.assert_allclose(pot.integral, [2 * 1600 * 0.034, 2 * 0.25 * 0.034])
    w = pot.weights()
    assert w[0] == 1.0
    assert w[1] == pytest.approx((0.25 * 0.068 + 1e-6) / (1600 * 0.068 + 1e-6))


@settings(max_examples=100, deadline=None)
@given(arrays(np.float64, (20, 3), elements=st.floats(-200, 200, width=64)))
def test_entries_lie_in_0_1(taus: np.ndarray) -> None:
    pot = TorquePotential(3)
    for tau in taus:
        pot.accumulate(tau, 0.034)
    w = pot.weights()
    assert np.all(w > 0) and np.all(w <= 1.0)
    assert w.max() == 1.0


def test_fresh_potential_is_identity_and_reset_forgets() -> None:
    pot = TorquePotential(2)
    np.testing.assert_array_equal(pot.matrix(), np.eye(2))
    pot.accumulate([10.0, 1.0], 1.0)
    pot.reset()
    np.testing.assert_array_equal(pot.integral, [0.0, 0.0])


def test_rejects_bad_input() -> None:
    pot = TorquePotential(2)
    with pytest.raises(NonFiniteError, match="tau_Nm"):
        pot.accumulate([np.nan, 0.0], 0.034)
    with pytest.raises(ValueError, match="dt_s"):
        pot.accumulate([1.0, 0.0], 0.0)
    with pytest.raises(ValueError, match="eps3"):
        TorquePotential(2, eps3=-1.0)
