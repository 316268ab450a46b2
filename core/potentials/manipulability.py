"""Φ1 = Ĵ⁺ Ĵ, the manipulability potential of eq. (8)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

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
        Ja = as_array(J, "J", (None, None))
        P = np.linalg.pinv(Ja, rcond=self.rcond) @ Ja
        return 0.5 * (P + P.T)
