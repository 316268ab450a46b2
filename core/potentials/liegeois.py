"""Liégeois's joint-range criterion H(θ) (1977) and its gradient, for gradient projection."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from core.potentials.joint_range import JointRange, validate_ranges
from core.validation import FloatArray, as_array


class LiegeoisCriterion:
    """Distance from the middle of the ranges (Liégeois 1977):

        H(θ) = (1/n) Σ_i ((θ_i − a_i) / (θmax_i − a_i))²,   a_i = (θmin_i + θmax_i) / 2,

    summed over the joints that have a range; n is the number of controlled joints.
    H is 0 with every ranged joint in the middle of its range and 1/n per joint at a
    limit; it is finite everywhere, also on and beyond a limit. Its gradient is

        ∂H/∂θ_i = (2/n) (θ_i − a_i) / (θmax_i − a_i)²   [1/deg],

    0 for a joint without a range.

    Source: A. Liégeois, "Automatic supervisory control of the configuration and
    behavior of multibody mechanisms", IEEE Trans. Systems, Man, and Cybernetics
    SMC-7(12), 868–871, 1977.

    Args:
        ranges_deg: one entry per controlled joint: (min, max) [deg] or ``None``.
    """

    def __init__(self, ranges_deg: Sequence[JointRange]) -> None:
        self.ranges_deg = validate_ranges(ranges_deg)
        n = len(self.ranges_deg)
        self._mid = np.zeros(n)
        self._half = np.ones(n)
        self._ranged = np.zeros(n, dtype=bool)
        for i, r in enumerate(self.ranges_deg):
            if r is not None:
                self._mid[i] = 0.5 * (r[0] + r[1])
                self._half[i] = 0.5 * (r[1] - r[0])
                self._ranged[i] = True

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.ranges_deg)

    def value(self, theta_deg: ArrayLike) -> float:
        """H(θ) [-] for angles of shape (n,) [deg]."""
        theta = as_array(theta_deg, "theta_deg", (self.n,))
        r = np.where(self._ranged, (theta - self._mid) / self._half, 0.0)
        return float(np.sum(r**2) / self.n)

    def gradient(self, theta_deg: ArrayLike) -> FloatArray:
        """∇H(θ), shape (n,) [1/deg], for angles of shape (n,) [deg]."""
        theta = as_array(theta_deg, "theta_deg", (self.n,))
        g = 2.0 / self.n * (theta - self._mid) / self._half**2
        return np.where(self._ranged, g, 0.0)
