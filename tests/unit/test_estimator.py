"""The Jacobian estimator of eq. (3), both modes."""

import numpy as np
import pytest

from core import InvalidParameterError, JacobianEstimator, NonFiniteError, ShapeError

TRUE_J = np.array([[-8.0, -5.0], [2.0, -3.0]])


def samples_to_converge(est: JacobianEstimator, seed: int, tol: float = 0.05) -> int:
    rng = np.random.default_rng(seed)
    for k in range(1, 2000):
        u = rng.normal(0.0, 1.0, 2)
        est.update(TRUE_J @ u, u)
        if np.abs(est.J - TRUE_J).max() < tol:
            return k
    return 2000


def test_broyden_converges_under_exciting_input() -> None:
    est = JacobianEstimator(np.array([[-10.0, -1.0], [0.0, 0.0]]), rho=0.5)
    assert samples_to_converge(est, seed=1) < 200
    np.testing.assert_allclose(est.J, TRUE_J, atol=0.05)


def test_update_explains_the_observed_motion_exactly_when_rho_small() -> None:
    est = JacobianEstimator(np.array([[-10.0, -1.0]]), rho=1e-9)
    u = np.array([0.3, -0.7])
    dx = np.array([2.5])
    J = est.update(dx, u)
    np.testing.assert_allclose(J @ u, dx, rtol=1e-6)


def test_direction_is_kept_when_u_parallel_to_jhat() -> None:
    J0 = np.array([[-10.0, -1.0]])
    est = JacobianEstimator(J0, rho=0.5)
    rng = np.random.default_rng(0)
    for _ in range(100):
        u = rng.normal() * est.J[0]  # u ∥ Ĵᵀ
        est.update(np.array([rng.normal() * 20.0]), u)
    ratio = est.J[0, 0] / est.J[0, 1]
    assert ratio == pytest.approx(10.0, rel=1e-9)
    assert not np.allclose(est.J, J0)  # the size did adapt


def test_rls_converges_in_fewer_samples_than_broyden() -> None:
    J0 = np.array([[-10.0, -1.0], [0.0, 0.0]])
    for seed in range(5):
        broyden = samples_to_converge(JacobianEstimator(J0, rho=0.5), seed)
        rls = samples_to_converge(
            JacobianEstimator(J0, mode="rls", W=100.0 * np.eye(2), forgetting=0.99), seed
        )
        assert rls < broyden, (seed, rls, broyden)


def test_rls_tracks_a_changing_jacobian_with_forgetting() -> None:
    est = JacobianEstimator(np.zeros((1, 2)), mode="rls", W=10 * np.eye(2), forgetting=0.95)
    rng = np.random.default_rng(3)
    for k in range(400):
        J = np.array([[-8.0, -5.0]]) if k < 200 else np.array([[-4.0, -6.0]])
        u = rng.normal(0, 1, 2)
        est.update(J @ u, u)
    np.testing.assert_allclose(est.J, [[-4.0, -6.0]], atol=0.05)


def test_reset_and_readonly_view() -> None:
    J0 = np.array([[-10.0, -1.0]])
    est = JacobianEstimator(J0)
    est.update(np.array([5.0]), np.array([1.0, 1.0]))
    assert not np.allclose(est.J, J0)
    est.reset()
    np.testing.assert_array_equal(est.J, J0)
    with pytest.raises(ValueError):
        est.J[0, 0] = 1.0
    est.reset(np.array([[-1.0, -10.0]]))
    np.testing.assert_array_equal(est.J, [[-1.0, -10.0]])


def test_rejects_bad_parameters_and_input() -> None:
    with pytest.raises(InvalidParameterError, match="rho"):
        JacobianEstimator(np.ones((1, 2)), rho=0.0)
    with pytest.raises(ShapeError, match="rho"):
        JacobianEstimator(np.ones((1, 2)), rho=[0.5, 0.5])
    with pytest.raises(InvalidParameterError, match="forgetting"):
        JacobianEstimator(np.ones((1, 2)), mode="rls", forgetting=1.5)
    with pytest.raises(InvalidParameterError, match="forgetting"):
        JacobianEstimator(np.ones((1, 2)), mode="rls", forgetting=0.0)
    with pytest.raises(InvalidParameterError, match="mode"):
        JacobianEstimator(np.ones((1, 2)), mode="kalman")  # type: ignore[arg-type]
    with pytest.raises(ShapeError, match="W"):
        JacobianEstimator(np.ones((1, 2)), W=np.eye(3))
    with pytest.raises(InvalidParameterError, match="W"):
        JacobianEstimator(np.ones((1, 2)), W=-np.eye(2))
    with pytest.raises(NonFiniteError, match="J0"):
        JacobianEstimator(np.array([[np.nan, 1.0]]))
    est = JacobianEstimator(np.ones((1, 2)))
    with pytest.raises(ShapeError, match="u"):
        est.update(np.array([1.0]), np.ones(3))
    with pytest.raises(NonFiniteError, match="dx"):
        est.update(np.array([np.inf]), np.ones(2))
    np.testing.assert_array_equal(est.J, np.ones((1, 2)))  # unchanged after errors
