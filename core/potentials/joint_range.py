"""Φ2, the range-of-motion potential of eqs. (9)–(10) (docs/METHOD.md §Joint limits)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import JointRangeError, ShapeError
from core.validation import FloatArray, as_array, positive_scalar

JointRange = tuple[float, float] | None
"""(min, max) [deg] of one joint, or ``None`` for a joint without a range."""


def validate_ranges(
    ranges_deg: Sequence[JointRange], field: str = "joint_ranges_deg"
) -> list[JointRange]:
    """Check each (min, max) [deg]: finite and min < max. ``None`` passes."""
    out: list[JointRange] = []
    for i, r in enumerate(ranges_deg):
        if r is None:
            out.append(None)
            continue
        try:
            lo, hi = (float(v) for v in r)
        except (TypeError, ValueError):
            raise JointRangeError(f"{field}[{i}]: expected (min, max) in deg, got {r!r}") from None
        if not (np.isfinite(lo) and np.isfinite(hi)):
            raise JointRangeError(f"{field}[{i}]: bounds must be finite, got ({lo}, {hi})")
        if lo >= hi:
            raise JointRangeError(f"{field}[{i}]: min must be < max, got min={lo} ≥ max={hi}")
        out.append((lo, hi))
    return out


class JointRangePotential:
    """Φ2 = diag(φ_i) (eqs. 9–10), from joint angles in degrees.

    For a joint with range (θmin, θmax):

        φ_i = 1 / ((θ_i − θmin)(θmax − θ_i))   while moving toward a limit,
        φ_i = ε2                               while moving away (or not moving),

    where "toward" means ``(θ_i − θmid) · u_i > 0`` for the last commanded motion
    ``u`` (docs/METHOD.md §Joint limits). On or beyond a limit the product is ≤ 0 and φ_i takes the
    finite ``cap``; φ_i never exceeds ``cap``. A joint without a range gets ε2.

    Args:
        ranges_deg: one entry per joint: (min, max) [deg] or ``None``.
        eps2: ε2 > 0 [1/deg²].
        cap: largest weight, > ε2 [1/deg²].
    """

    def __init__(
        self, ranges_deg: Sequence[JointRange], *, eps2: float = 1e-3, cap: float = 1e6
    ) -> None:
        self.ranges_deg = validate_ranges(ranges_deg)
        self.eps2 = positive_scalar(eps2, "eps2")
        self.cap = positive_scalar(cap, "cap")
        if self.cap <= self.eps2:
            raise JointRangeError(f"cap: must be > eps2, got cap={self.cap} ≤ eps2={self.eps2}")
        self._eps2_row = np.full(self.n, self.eps2)
        # (joint, min, max, middle) of each joint that has a range [deg]
        self._ranged = [
            (i, r[0], r[1], 0.5 * (r[0] + r[1]))
            for i, r in enumerate(self.ranges_deg)
            if r is not None
        ]

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.ranges_deg)

    def weights(self, theta_deg: ArrayLike, last_u_deg: ArrayLike) -> FloatArray:
        """Return the diagonal (φ_1 … φ_n), shape (n,) [1/deg²].

        Args:
            theta_deg: joint angles, shape (n,) [deg].
            last_u_deg: last commanded joint displacement, shape (n,) [deg].
        """
        theta = as_array(theta_deg, "theta_deg", (self.n,))
        u = as_array(last_u_deg, "last_u_deg", (self.n,))
        return self._weights(theta, u)

    def _weights(self, theta: FloatArray, u: FloatArray) -> FloatArray:
        """:meth:`weights` of checked inputs (float64, shape (n,), finite)."""
        if not self._ranged:
            return self._eps2_row.copy()
        return np.array(self._weights_list(theta.tolist(), u.tolist()))

    def _weights_list(self, th: list[float], uu: list[float]) -> list[float]:
        """:meth:`_weights` of angles and last step as lists of Python floats (n each)."""
        phi = [self.eps2] * len(th)
        inv_cap = 1.0 / self.cap
        for i, lo, hi, mid in self._ranged:
            t = th[i]
            if (t - mid) * uu[i] <= 0.0:
                continue
            product = (t - lo) * (hi - t)
            phi[i] = self.cap if product <= inv_cap else 1.0 / product
        return phi

    def matrix(self, theta_deg: ArrayLike, last_u_deg: ArrayLike) -> FloatArray:
        """Return Φ2 = diag(φ), shape (n, n) [1/deg²]."""
        return np.diag(self.weights(theta_deg, last_u_deg))

    def limit_scale(self, theta_deg: ArrayLike, u_deg: ArrayLike) -> float:
        """Largest s ∈ [0, 1] such that ``θ + s·u`` crosses no limit (strict mode).

        A joint already beyond a limit may still move back toward the range.
        """
        theta = as_array(theta_deg, "theta_deg", (self.n,))
        u = as_array(u_deg, "u_deg", (self.n,))
        if theta.shape != u.shape:
            raise ShapeError("u_deg: must match theta_deg")
        s = 1.0
        for i, r in enumerate(self.ranges_deg):
            if r is None or u[i] == 0.0:
                continue
            lo, hi = r
            bound = hi if u[i] > 0 else lo
            room = (bound - theta[i]) / u[i]
            s = min(s, max(0.0, room))
        return s
