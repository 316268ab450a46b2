"""Hypothesis strategies and independent reference formulas for the control-method tests.

The references are written from the published equations, not from core/: the
minimum W-norm least-squares solution ``W⁻¹Jᵀ (J W⁻¹ Jᵀ)⁺ v`` (which equals eq. (6)
for a full-rank J and stays exact for a rank-deficient one), Liégeois's gradient and
Chan–Dubey's weights.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from core import Method, MethodSettings, Observation, make_method

Range = tuple[float, float] | None


@dataclass(frozen=True)
class StepCase:
    """One first step: Ĵ(0) or J, ranges, angles, features, targets, gain."""

    J: np.ndarray  # (m, n) [px/deg]
    ranges: list[Range]  # n entries [deg]
    theta: np.ndarray  # (n,) [deg]
    x: np.ndarray  # (m,) [px]
    xd: np.ndarray  # (m,) [px]
    xd_next: np.ndarray  # (m,) [px]
    gain: float  # K [-]
    rank_deficient: bool

    @property
    def m(self) -> int:
        return self.J.shape[0]

    @property
    def n(self) -> int:
        return self.J.shape[1]

    @property
    def v(self) -> np.ndarray:
        """−K e [px]."""
        return -self.gain * (self.x - self.xd)


def _well_conditioned(draw: st.DrawFn, rows: int, cols: int) -> np.ndarray:
    M = draw(arrays(np.float64, (rows, cols), elements=st.floats(-10, 10, width=64)))
    sv = np.linalg.svd(M, compute_uv=False)
    if sv.min() < 0.3 or sv.max() / sv.min() > 1e3:
        M = M + np.eye(rows, cols) * (1.0 + sv.max())
    return M


@st.composite
def step_cases(draw: st.DrawFn, *, max_n: int = 6) -> StepCase:
    """A random step problem; about a third have a rank-deficient J, and angles are
    often exactly on a limit (or beyond it)."""
    n = draw(st.integers(2, max_n))
    m = draw(st.integers(1, n))
    deficient = draw(st.integers(0, 2)) == 0
    if deficient:
        r = draw(st.integers(0, m - 1))
        J = (
            np.zeros((m, n))
            if r == 0
            else _well_conditioned(draw, m, r) @ _well_conditioned(draw, r, n)
        )
    else:
        J = _well_conditioned(draw, m, n)
    ranges: list[Range] = []
    theta = np.zeros(n)
    for i in range(n):
        lo = draw(st.floats(-120, 100, width=64))
        width = draw(st.floats(1.0, 60.0, width=64))
        has_range = draw(st.integers(0, 3)) > 0
        ranges.append((lo, lo + width) if has_range else None)
        where = draw(st.sampled_from(["inside", "inside", "lo", "hi", "below", "above"]))
        if where == "lo":
            theta[i] = lo
        elif where == "hi":
            theta[i] = lo + width
        elif where == "below":
            theta[i] = lo - draw(st.floats(0.01, 20, width=64))
        elif where == "above":
            theta[i] = lo + width + draw(st.floats(0.01, 20, width=64))
        else:
            theta[i] = lo + width * draw(st.floats(0.01, 0.99, width=64))
    px = st.floats(-300, 300, width=64)
    x = draw(arrays(np.float64, (m,), elements=px))
    xd = draw(arrays(np.float64, (m,), elements=px))
    xd_next = xd + draw(arrays(np.float64, (m,), elements=st.floats(-5, 5, width=64)))
    gain = draw(st.floats(0.01, 1.0, width=64))
    return StepCase(J, ranges, theta, x, xd, xd_next, gain, deficient)


def weighted_least_norm(J: np.ndarray, w: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Minimum Σ w_i u_i² least-squares solution of J u = v: W⁻¹Jᵀ(JW⁻¹Jᵀ)⁺ v [deg]."""
    Winv = np.diag(1.0 / w)
    M = J @ Winv @ J.T
    return Winv @ J.T @ np.linalg.pinv(M, rcond=1e-10, hermitian=True) @ v


def least_norm_matrix(J: np.ndarray) -> np.ndarray:
    """J⁺ = Jᵀ(JJᵀ)⁺, shape (n, m)."""
    return J.T @ np.linalg.pinv(J @ J.T, rcond=1e-10, hermitian=True)


def liegeois_gradient(theta: np.ndarray, ranges: list[Range]) -> np.ndarray:
    """∂/∂θ of (1/n) Σ ((θ − a)/(θmax − a))² [1/deg]; 0 without a range."""
    n = len(theta)
    g = np.zeros(n)
    for i, r in enumerate(ranges):
        if r is not None:
            a = (r[0] + r[1]) / 2
            g[i] = 2 * (theta[i] - a) / (n * (r[1] - a) ** 2)
    return g


def chan_dubey_weights(
    theta: np.ndarray, previous: np.ndarray | None, ranges: list[Range], cap: float
) -> np.ndarray:
    """w_i = 1 + |∂H/∂θ_i| [per rad] if |∂H/∂θ_i| did not fall since ``previous``, else 1.

    On or beyond a limit the gradient is infinite: w = cap while the joint moves
    outward (or stands still), 1 while it moves back; every w ≤ cap.
    """

    def grad_rad(t: float, lo: float, hi: float) -> float:
        if not lo < t < hi:
            return np.inf
        return abs((hi - lo) ** 2 * (2 * t - hi - lo) / (4 * (hi - t) ** 2 * (t - lo) ** 2)) * (
            180 / np.pi
        )

    w = np.ones(len(theta))
    for i, r in enumerate(ranges):
        if r is None:
            continue
        lo, hi = r
        g = grad_rad(theta[i], lo, hi)
        if np.isinf(g):
            moving_out = (
                previous is None or (theta[i] - (lo + hi) / 2) * (theta[i] - previous[i]) >= 0
            )
            w[i] = cap if moving_out else 1.0
        else:
            toward = previous is None or g >= grad_rad(previous[i], lo, hi)
            w[i] = min(1 + g, cap) if toward else 1.0
    return w


def observation(case: StepCase, theta: np.ndarray | None = None) -> Observation:
    """The observation of ``case`` (torques zero; x_d(k+1) included)."""
    return Observation(
        features_px=case.x,
        target_px=case.xd,
        theta_deg=case.theta if theta is None else theta,
        tau_Nm=np.zeros(case.n),
        period_s=0.034,
        next_target_px=case.xd_next,
    )


def method_for(name: str, case: StepCase, **settings: Any) -> Method:
    """The method ``name`` with Ĵ(0) = case.J, its ranges and gain, no step cap."""
    return make_method(
        name,
        MethodSettings(
            J0=case.J,
            gain=case.gain,
            joint_ranges_deg=case.ranges,
            max_step_deg=1e12,
            **settings,
        ),
    )


def close(actual: np.ndarray, expected: np.ndarray) -> None:
    """Equal to rounding: relative 1e-6 of the largest entry involved."""
    scale = 1.0 + max(np.abs(expected).max(initial=0.0), np.abs(actual).max(initial=0.0))
    np.testing.assert_allclose(actual, expected, rtol=1e-6, atol=1e-8 * scale)
