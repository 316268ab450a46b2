"""Properties of the weighted pseudo-inverse, eq. (6)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core import InvalidParameterError, ManipulabilityPotential, ShapeError
from core import weighted_pseudo_inverse as wpinv

elements = st.floats(-10, 10, allow_nan=False, width=64)


@st.composite
def problem(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(2, 7))
    m = draw(st.integers(1, n - 1))
    J = draw(arrays(np.float64, (m, n), elements=elements))
    sv = np.linalg.svd(J, compute_uv=False)
    if sv.min() < 0.1 or sv.max() / sv.min() > 1e3:
        J = J + np.eye(m, n) * (1.0 + sv.max())
    B = draw(arrays(np.float64, (n, n), elements=st.floats(-3, 3, width=64)))
    d = draw(arrays(np.float64, (n,), elements=st.floats(1e-3, 10, width=64)))
    Phi = B @ B.T + np.diag(d)
    return J, Phi


@settings(max_examples=200, deadline=None)
@given(problem())
def test_right_inverse_for_full_row_rank(p: tuple[np.ndarray, np.ndarray]) -> None:
    J, Phi = p
    Jp = wpinv(J, Phi)
    assert Jp.shape == (J.shape[1], J.shape[0])
    np.testing.assert_allclose(J @ Jp, np.eye(J.shape[0]), atol=1e-7)


@settings(max_examples=200, deadline=None)
@given(problem(), st.data())
def test_null_space_motion_never_lowers_the_cost(
    p: tuple[np.ndarray, np.ndarray], data: st.DataObject
) -> None:
    J, Phi = p
    m, n = J.shape
    xdot = data.draw(arrays(np.float64, (m,), elements=elements))
    z = data.draw(arrays(np.float64, (n,), elements=elements))
    N = np.eye(n) - np.linalg.pinv(J) @ J
    theta = wpinv(J, Phi) @ xdot
    other = theta + N @ z
    cost = theta @ Phi @ theta
    assert other @ Phi @ other >= cost - 1e-7 * max(1.0, abs(cost))


@settings(max_examples=100, deadline=None)
@given(problem())
def test_matches_the_closed_form_when_well_conditioned(p: tuple[np.ndarray, np.ndarray]) -> None:
    J, Phi = p
    Pinv = np.linalg.inv(Phi)
    closed = Pinv @ J.T @ np.linalg.inv(J @ Pinv @ J.T)
    np.testing.assert_allclose(wpinv(J, Phi), closed, rtol=1e-6, atol=1e-8)


@settings(max_examples=100, deadline=None)
@given(problem(), st.floats(1e-9, 1e-3))
def test_phi1_plus_eps_gives_the_least_norm_inverse(
    p: tuple[np.ndarray, np.ndarray], eps: float
) -> None:
    # rounding in the null space of Φ1 is amplified by cond(Φ) = 1/ε: ε ≥ 1e-9 keeps
    # the result within 1e-6 of Ĵ⁺ (the default regulariser is 1e-9)
    J, _ = p
    Phi = ManipulabilityPotential().matrix(J) + eps * np.eye(J.shape[1])
    ref = np.linalg.pinv(J)
    np.testing.assert_allclose(wpinv(J, Phi), ref, rtol=1e-5, atol=1e-6 * np.abs(ref).max())


def test_diagonal_weight_shares_motion_inversely() -> None:
    J = np.array([[-10.0, -5.0]])
    Jp = wpinv(J, np.diag([1.0, 1e-4]))
    # u_i ∝ J_i / Φ_ii: the cheap joint takes almost everything
    assert abs(Jp[1, 0]) > 1000 * abs(Jp[0, 0])


def test_near_singular_stays_finite_and_bounded() -> None:
    J = np.array([[1e-12, -1e-12]])
    Jp = wpinv(J, np.eye(2))
    assert np.all(np.isfinite(Jp))
    assert np.abs(Jp).max() < 1e7
    Jz = wpinv(np.zeros((1, 2)), np.eye(2))
    np.testing.assert_array_equal(Jz, np.zeros((2, 1)))


def test_rejects_bad_input_naming_the_field() -> None:
    with pytest.raises(ShapeError, match="Phi"):
        wpinv(np.ones((1, 2)), np.eye(3))
    with pytest.raises(InvalidParameterError, match="Phi: must be positive definite"):
        wpinv(np.ones((1, 2)), np.diag([1.0, 0.0]))
    with pytest.raises(InvalidParameterError, match="symmetric"):
        wpinv(np.ones((1, 2)), np.array([[1.0, 0.5], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="J: must be finite"):
        wpinv(np.array([[np.nan, 1.0]]), np.eye(2))
    with pytest.raises(ShapeError, match="m ≤ n"):
        wpinv(np.ones((3, 2)), np.eye(2))


@st.composite
def rank_deficient(draw: st.DrawFn) -> tuple[np.ndarray, np.ndarray]:
    n = draw(st.integers(2, 7))
    m = draw(st.integers(2, n))
    r = draw(st.integers(1, m - 1))
    factor = st.floats(-10, 10, width=64)
    A = draw(arrays(np.float64, (m, r), elements=factor)) + 20 * np.eye(m, r)
    B = draw(arrays(np.float64, (r, n), elements=factor)) + 20 * np.eye(r, n)
    d = draw(arrays(np.float64, (n,), elements=st.floats(1e-2, 10, width=64)))
    return A @ B, np.diag(d)


@settings(max_examples=200, deadline=None)
@given(rank_deficient())
def test_rank_deficient_gives_the_minimum_phi_norm_least_squares_inverse(
    p: tuple[np.ndarray, np.ndarray],
) -> None:
    # W⁻¹Jᵀ(JW⁻¹Jᵀ)⁺: exact, not a damped version of the numerically-zero directions
    J, Phi = p
    Pinv = np.linalg.inv(Phi)
    ref = Pinv @ J.T @ np.linalg.pinv(J @ Pinv @ J.T, rcond=1e-10, hermitian=True)
    np.testing.assert_allclose(wpinv(J, Phi), ref, rtol=1e-6, atol=1e-9 * np.abs(ref).max())


def test_an_overflowing_estimate_raises_instead_of_giving_a_zero_inverse() -> None:
    # Ĵ·Φ^(-1/2) overflows to inf: its SVD is NaN, and the rank cut would drop every
    # singular value and return J# = 0 (a silent u = 0) without this check
    from core.exceptions import NumericalError

    with pytest.raises(NumericalError, match="overflow"):
        wpinv(np.array([[1e308, 1e308]]), 1e-9 * np.eye(2))
