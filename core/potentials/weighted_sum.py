"""Φ = α1 Φ1 + α2 Φ2 + α3 Φ3 + εI, eq. (13) plus a regulariser (docs/METHOD.md §Regulariser)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import InvalidParameterError, ShapeError
from core.validation import FloatArray, as_array, positive_scalar


def validate_alpha(alpha: Sequence[float] | ArrayLike, field: str = "alpha") -> FloatArray:
    """Return (α1, α2, α3) as a finite array of shape (3,) with every α ≥ 0."""
    a = as_array(alpha, field, (3,))
    if np.any(a < 0):
        raise InvalidParameterError(f"{field}: every α must be ≥ 0, got {a.tolist()}")
    return a


class WeightedPotential:
    """Combine the three potentials: ``Φ = α1 Φ1 + α2 Φ2 + α3 Φ3 + εI`` (eq. 13).

    Args:
        alpha: (α1, α2, α3), each ≥ 0 [-].
        epsilon: ε > 0, the regulariser that keeps Φ positive definite [-].
    """

    def __init__(self, alpha: Sequence[float] | ArrayLike, *, epsilon: float = 1e-9) -> None:
        self.alpha = validate_alpha(alpha)
        self.epsilon = positive_scalar(epsilon, "epsilon")
        self._eps_eye: FloatArray | None = None

    def matrix(self, phi1: ArrayLike, phi2: ArrayLike, phi3: ArrayLike) -> FloatArray:
        """Return Φ, shape (n, n), from Φ1, Φ2, Φ3 each of shape (n, n)."""
        p1 = as_array(phi1, "phi1", (None, None))
        n = p1.shape[0]
        if p1.shape != (n, n):
            raise ShapeError(f"phi1: must be square, got {p1.shape}")
        p2 = as_array(phi2, "phi2", (n, n))
        p3 = as_array(phi3, "phi3", (n, n))
        return self._matrix(p1, p2, p3)

    def _matrix(self, p1: FloatArray, p2: FloatArray, p3: FloatArray) -> FloatArray:
        """:meth:`matrix` of checked Φ1, Φ2, Φ3 (float64, finite, each (n, n)).

        The result is exactly symmetric.
        """
        n = p1.shape[0]
        eps_eye = self._eps_eye
        if eps_eye is None or eps_eye.shape[0] != n:
            eps_eye = self._eps_eye = self.epsilon * np.eye(n)
        a1, a2, a3 = self.alpha
        Phi = a1 * p1 + a2 * p2 + a3 * p3 + eps_eye
        return 0.5 * (Phi + Phi.T)

    def with_alpha(self, alpha: Sequence[float] | ArrayLike) -> WeightedPotential:
        """A copy with new α (validated)."""
        return WeightedPotential(alpha, epsilon=self.epsilon)
