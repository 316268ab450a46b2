"""Every method closes the loop on the planar model (tests/support/planar_model.py).

The schedule is the paper's staircase (0 → −60 → +60 → 0 px in 10 px steps) and W1's
range is 47–53°. From the paper's Ĵ(0) = (−10, −1) the least-norm solution keeps the
direction of Ĵ(0) and barely moves W1; from (−1, −10) it hands the task to W1, which
then leaves its range unless the method guards it.
"""

import numpy as np
import pytest

from core import method_names
from tests.support.planar_model import (
    ClosedLoopResult,
    planar_method,
    run_method,
    sine_offsets,
    staircase_offsets,
)

PAPER_J0 = (-10.0, -1.0)
FLIPPED_J0 = (-1.0, -10.0)
OFFSETS, STEPS = staircase_offsets(dwell=30)


def staircase(name: str, J0: tuple[float, float]) -> ClosedLoopResult:
    return run_method(planar_method(name, J0), offsets=OFFSETS, steps=STEPS)


@pytest.fixture(scope="module")
def runs() -> dict[tuple[str, tuple[float, float]], ClosedLoopResult]:
    return {(n, j0): staircase(n, j0) for n in method_names() for j0 in (PAPER_J0, FLIPPED_J0)}


def w1_excursion_deg(r: ClosedLoopResult, lo: float = 47.0, hi: float = 53.0) -> float:
    """Largest distance of W1 outside its range [deg] (0 when always inside)."""
    w1 = r.theta_deg[:, 1]
    return float(max(0.0, lo - w1.min(), w1.max() - hi))


@pytest.mark.parametrize("name", method_names())
@pytest.mark.parametrize("J0", [PAPER_J0, FLIPPED_J0])
def test_every_method_settles_on_every_level(runs: dict, name: str, J0: tuple) -> None:
    r = runs[(name, J0)]
    # K = 0.05 leaves ≈ 0.95³⁰ ≈ 23 % of a 10 px step after a 30-sample level (more
    # while Ĵ is still being learned); the last level is held for 180 samples
    for end in range(59, STEPS - 150, 30):
        assert abs(r.e_px[end]) < 7.5, (name, J0, end)
    assert abs(r.e_px[-1]) < 0.01
    assert np.abs(r.u_deg).max() < 1.0  # no wild command on the way


def test_plain_pseudo_inverse_follows_j0_and_breaks_the_range(runs: dict) -> None:
    assert runs[("adaptive_pinv", PAPER_J0)].share()[0] > 0.85  # mostly S2: W1 stays in
    assert w1_excursion_deg(runs[("adaptive_pinv", PAPER_J0)]) == 0.0
    flipped = runs[("adaptive_pinv", FLIPPED_J0)]
    assert flipped.share()[1] > 0.85
    assert w1_excursion_deg(flipped) > 4.0


@pytest.mark.parametrize("name", ["adaptive_gradient_projection", "adaptive_wln"])
@pytest.mark.parametrize("J0", [PAPER_J0, FLIPPED_J0, (-5.0, -5.0)])
def test_range_methods_keep_w1_in_range_from_any_j0(runs: dict, name: str, J0: tuple) -> None:
    r = runs[(name, J0)] if (name, J0) in runs else staircase(name, J0)
    assert w1_excursion_deg(r) == 0.0, (name, J0)
    # and the redundancy is used: S2 takes over where W1 may not go
    if J0 == FLIPPED_J0:
        assert r.share()[0] > 0.5


def test_the_papers_method_keeps_w1_near_its_range_and_shares_the_task(runs: dict) -> None:
    for J0 in (PAPER_J0, FLIPPED_J0):
        r = runs[("adaptive_wpinv", J0)]
        assert w1_excursion_deg(r) < 1.0  # Φ2 is soft: a small overshoot at the limits
        assert 0.25 < r.share()[1] < 0.75  # W1 (light) works, S2 (heavy) near the limits


def test_the_oracle_does_not_depend_on_j0(runs: dict) -> None:
    a, b = runs[("calibrated_ibvs", PAPER_J0)], runs[("calibrated_ibvs", FLIPPED_J0)]
    np.testing.assert_array_equal(a.u_deg, b.u_deg)


@pytest.mark.parametrize("name", method_names())
def test_feedforward_cuts_the_sine_tracking_error_at_least_in_half(name: str) -> None:
    sine = sine_offsets(40.0, 150.0)  # 40 px, 150 samples ≈ 5.1 s per period

    def rms(ff: bool) -> float:
        m = planar_method(name, PAPER_J0, feedforward=ff, w1_range_deg=(20.0, 80.0))
        e = run_method(m, offsets=sine, steps=750).e_px[300:]  # after two periods
        return float(np.sqrt(np.mean(e**2)))

    without, with_ff = rms(False), rms(True)
    assert without > 10.0  # pure feedback lags: ≈ Δx_d / K per sample
    assert with_ff < 0.5 * without, (name, without, with_ff)
