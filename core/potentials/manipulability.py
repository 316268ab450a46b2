"""Φ1 = Ĵ⁺ Ĵ, the manipulability potential of eq. (8)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from core.pseudo_inverse import _NORMAL_SQUARE
from core.validation import FloatArray, as_array, positive_scalar


class ManipulabilityPotential:
    """Φ1 = Ĵ⁺ Ĵ (eq. 8): the orthogonal projector onto the row space of ``Ĵ``.

    Φ1 has rank m < n, so it is only usable with the regulariser ``εI`` of
    :class:`~core.potentials.WeightedPotential` (docs/METHOD.md §Regulariser); with it the weighted
    pseudo-inverse reduces to the least-norm ``Ĵ⁺``.

    Args:
        rcond: relative singular-value cut-off of the pseudo-inverse.
    """

    def __init__(self, *, rcond: float = 1e-12) -> None:
        self.rcond = positive_scalar(rcond, "rcond")

    def matrix(self, J: ArrayLike) -> FloatArray:
        """Return Φ1, shape (n, n) [-], for ``Ĵ`` of shape (m, n) [px/deg]."""
        return self._matrix(as_array(J, "J", (None, None)))

    def _matrix(self, J: FloatArray) -> FloatArray:
        """:meth:`matrix` of a checked ``Ĵ`` (float64, finite)."""
        P = np.linalg.pinv(J, rcond=self.rcond) @ J
        return 0.5 * (P + P.T)

    def _matrix_quick(self, J: FloatArray) -> FloatArray:
        """:meth:`_matrix`, for one row ``j`` in the closed form ``jᵀj / |j|²``.

        Equal to :meth:`_matrix` up to rounding (the last bits differ from the SVD's):
        for a Φ1 that only reports, not one that weighs (α1 = 0).
        """
        if J.shape[0] == 1 and self.rcond < 1.0:
            j = J[0]
            ss = float(j @ j)
            if _NORMAL_SQUARE[0] < ss < _NORMAL_SQUARE[1]:  # else the SVD (no under/overflow)
                return np.multiply.outer(j, j) / ss  # exactly symmetric
        return self._matrix(J)
