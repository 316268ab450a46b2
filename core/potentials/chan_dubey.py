"""Chan and Dubey's joint-limit criterion (1995) and the weights of their weighted least norm."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import JointRangeError
from core.potentials.joint_range import JointRange, validate_ranges
from core.validation import FloatArray, as_array, positive_scalar

DEG_PER_RAD = 180.0 / np.pi


class ChanDubeyCriterion:
    """Joint-limit performance criterion and WLN weights of Chan and Dubey (1995).

    For the joints that have a range (θmin, θmax):

        H(θ) = Σ_i (θmax_i − θmin_i)² / (4 (θmax_i − θ_i)(θ_i − θmin_i)),

        ∂H/∂θ_i = (θmax_i − θmin_i)² (2θ_i − θmax_i − θmin_i)
                  / (4 (θmax_i − θ_i)² (θ_i − θmin_i)²),

    H is 1 per joint in the middle of its range and grows without bound at a limit.
    The weighted least-norm weights are

        w_i = 1 + |∂H/∂θ_i|   if Δ|∂H/∂θ_i| ≥ 0 (moving toward a limit, or not moving),
        w_i = 1               if Δ|∂H/∂θ_i| < 0 (moving away from the limit),

    with Δ the change since the previous sample. H does not depend on the unit of
    θ, its gradient does: as in the paper, ∂H/∂θ is taken per radian (SI). A joint
    without a range gets w = 1.

    Where the paper's weight is infinite this one is finite: on or beyond a limit,
    or where 1 + |∂H/∂θ| exceeds ``cap``, w = ``cap`` while the joint moves outward
    (or stands still), and 1 while it moves back toward the middle. On the first
    sample (no previous angle) every joint counts as moving toward its limit.

    Source: T. F. Chan and R. V. Dubey, "A weighted least-norm solution based scheme
    for avoiding joint limits for redundant joint manipulators", IEEE Trans. Robotics
    and Automation 11(2), 286–292, 1995.

    Args:
        ranges_deg: one entry per controlled joint: (min, max) [deg] or ``None``.
        cap: largest weight, > 1 [-].
    """

    def __init__(self, ranges_deg: Sequence[JointRange], *, cap: float = 1e6) -> None:
        self.ranges_deg = validate_ranges(ranges_deg)
        self.cap = positive_scalar(cap, "cap")
        if self.cap <= 1.0:
            raise JointRangeError(f"cap: must be > 1 (the weight of a free joint), got {cap}")

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.ranges_deg)

    def _inside(self, i: int, theta: float) -> bool:
        r = self.ranges_deg[i]
        return r is not None and r[0] < theta < r[1]

    def value(self, theta_deg: ArrayLike) -> float:
        """H(θ) [-] for angles of shape (n,) [deg]; ``inf`` on or beyond a limit."""
        theta = as_array(theta_deg, "theta_deg", (self.n,))
        total = 0.0
        for i, r in enumerate(self.ranges_deg):
            if r is None:
                continue
            if not self._inside(i, theta[i]):
                return float("inf")
            lo, hi = r
            total += (hi - lo) ** 2 / (4.0 * (hi - theta[i]) * (theta[i] - lo))
        return total

    def gradient(self, theta_deg: ArrayLike) -> FloatArray:
        """∂H/∂θ, shape (n,) [1/rad]: 0 without a range, ±inf on or beyond a limit."""
        theta = as_array(theta_deg, "theta_deg", (self.n,))
        g = np.zeros(self.n)
        for i, r in enumerate(self.ranges_deg):
            if r is None:
                continue
            lo, hi = r
            t = theta[i]
            if not self._inside(i, t):
                g[i] = np.inf if t >= hi else -np.inf
                continue
            per_deg = (hi - lo) ** 2 * (2.0 * t - hi - lo) / (4.0 * (hi - t) ** 2 * (t - lo) ** 2)
            g[i] = per_deg * DEG_PER_RAD
        return g

    def weights(self, theta_deg: ArrayLike, previous_theta_deg: ArrayLike | None) -> FloatArray:
        """The diagonal of W, shape (n,), each in [1, cap] [-].

        Args:
            theta_deg: angles θ(k), shape (n,) [deg].
            previous_theta_deg: angles θ(k−1), shape (n,) [deg], or ``None`` on the
                first sample.
        """
        theta = as_array(theta_deg, "theta_deg", (self.n,))
        prev = (
            None
            if previous_theta_deg is None
            else as_array(previous_theta_deg, "previous_theta_deg", (self.n,))
        )
        g_now = np.abs(self.gradient(theta))
        g_prev = None if prev is None else np.abs(self.gradient(prev))
        w = np.ones(self.n)
        for i, r in enumerate(self.ranges_deg):
            if r is None:
                continue
            if self._inside(i, theta[i]):
                toward = g_prev is None or bool(g_now[i] >= g_prev[i])
                w[i] = min(1.0 + g_now[i], self.cap) if toward else 1.0
            else:
                mid = 0.5 * (r[0] + r[1])
                toward = prev is None or (theta[i] - mid) * (theta[i] - prev[i]) >= 0.0
                w[i] = self.cap if toward else 1.0
        return w

    def matrix(self, theta_deg: ArrayLike, previous_theta_deg: ArrayLike | None) -> FloatArray:
        """W = diag(w), shape (n, n) [-]."""
        return np.diag(self.weights(theta_deg, previous_theta_deg))
