"""Φ2, eqs. (9)–(10): direction rule, cap, joints without a range."""

import itertools

import numpy as np
import pytest

from core import JointRangeError, JointRangePotential

RANGES = [None, (47.0, 53.0)]


def test_toward_a_limit_gets_the_barrier_and_away_gets_eps2() -> None:
    pot = JointRangePotential(RANGES, eps2=1e-3)
    toward_max = pot.weights([30.0, 52.0], [0.0, +0.1])
    assert toward_max[1] == pytest.approx(1.0 / ((52.0 - 47.0) * (53.0 - 52.0)))
    away_from_max = pot.weights([30.0, 52.0], [0.0, -0.1])
    assert away_from_max[1] == pytest.approx(1e-3)
    toward_min = pot.weights([30.0, 48.0], [0.0, -0.1])
    assert toward_min[1] == pytest.approx(1.0 / (1.0 * 5.0))
    away_from_min = pot.weights([30.0, 48.0], [0.0, +0.1])
    assert away_from_min[1] == pytest.approx(1e-3)
    still = pot.weights([30.0, 52.0], [0.0, 0.0])
    assert still[1] == pytest.approx(1e-3)


def test_joint_without_range_gets_eps2_whatever_it_does() -> None:
    pot = JointRangePotential(RANGES, eps2=2e-3)
    for theta, u in [(-80.0, -1.0), (0.0, 1.0), (90.0, 1.0)]:
        assert pot.weights([theta, 50.0], [u, 0.0])[0] == pytest.approx(2e-3)


def test_barrier_grows_toward_the_limit() -> None:
    pot = JointRangePotential(RANGES)
    w = [pot.weights([0.0, t], [0.0, 1.0])[1] for t in (50.5, 51.5, 52.5, 52.9, 52.99)]
    assert all(b > a for a, b in itertools.pairwise(w))


@pytest.mark.parametrize("theta", [53.0, 53.5, 60.0, 47.0, 40.0])
def test_cap_on_and_beyond_a_limit(theta: float) -> None:
    pot = JointRangePotential(RANGES, cap=1e5)
    u = 1.0 if theta >= 50 else -1.0
    phi = pot.weights([0.0, theta], [0.0, u])[1]
    assert phi == 1e5
    assert np.isfinite(phi) and phi > 0


def test_weight_never_exceeds_cap_just_inside() -> None:
    pot = JointRangePotential(RANGES, cap=1e3)
    assert pot.weights([0.0, 53.0 - 1e-9], [0.0, 1.0])[1] == 1e3


def test_matrix_is_diagonal_and_positive() -> None:
    P = JointRangePotential(RANGES).matrix([10.0, 51.0], [0.3, 0.2])
    assert np.allclose(P, np.diag(np.diag(P)))
    assert np.all(np.diag(P) > 0)


def test_limit_scale_stops_at_the_limit() -> None:
    pot = JointRangePotential(RANGES)
    assert pot.limit_scale([0.0, 52.0], [5.0, 2.0]) == pytest.approx(0.5)
    assert pot.limit_scale([0.0, 50.0], [5.0, 1.0]) == 1.0
    assert pot.limit_scale([0.0, 54.0], [0.0, 1.0]) == 0.0
    assert pot.limit_scale([0.0, 54.0], [0.0, -1.0]) == 1.0  # moving back is allowed


def test_rejects_malformed_ranges() -> None:
    with pytest.raises(JointRangeError, match=r"joint_ranges_deg\[1\]: min must be < max"):
        JointRangePotential([None, (53.0, 47.0)])
    with pytest.raises(JointRangeError, match=r"joint_ranges_deg\[0\]"):
        JointRangePotential([(1.0, 1.0)])
    with pytest.raises(JointRangeError, match="finite"):
        JointRangePotential([(0.0, float("nan"))])
    with pytest.raises(JointRangeError, match="cap"):
        JointRangePotential(RANGES, eps2=1.0, cap=0.5)
