"""Φ3, the torque potential of eqs. (11)–(12): accumulated squared torque, normalised."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import ShapeError
from core.validation import FloatArray, as_array, positive_scalar


class TorquePotential:
    """Φ3 = diag(∫ τ_i² dt + ε3) / max_i(∫ τ_i² dt + ε3) (eqs. 11–12; docs/METHOD.md §Potentials).

    Joints that have spent little torque get small weights, so they take more of
    the task. The entries lie in (0, 1].

    Args:
        n: number of joints.
        eps3: ε3 > 0 [N²·m²·s].
    """

    def __init__(self, n: int, *, eps3: float = 1e-6) -> None:
        if int(n) != n or n < 1:
            raise ShapeError(f"n: must be a positive integer, got {n!r}")
        self.n = int(n)
        self.eps3 = positive_scalar(eps3, "eps3")
        self._integral = np.zeros(self.n)

    @property
    def integral(self) -> FloatArray:
        """∫ τ_i² dt so far, shape (n,) [N²·m²·s] (a copy)."""
        return self._integral.copy()

    def reset(self) -> None:
        """Forget the accumulated torque."""
        self._integral[:] = 0.0

    def accumulate(self, tau_Nm: ArrayLike, dt_s: float) -> None:
        """Add ``τ² · dt`` for one period.

        Args:
            tau_Nm: joint torques over the period, shape (n,) [N·m].
            dt_s: period length (> 0) [s].
        """
        self._accumulate(as_array(tau_Nm, "tau_Nm", (self.n,)), positive_scalar(dt_s, "dt_s"))

    def _accumulate(self, tau: FloatArray, dt: float) -> None:
        """:meth:`accumulate` of checked inputs (shape (n,), finite; dt > 0)."""
        self._integral += tau**2 * dt

    def weights(self) -> FloatArray:
        """Return the normalised diagonal, shape (n,), entries in (0, 1]."""
        return np.array(self._weights_list(self._integral.tolist()))

    def _weights_list(self, integral: list[float]) -> list[float]:
        """:meth:`weights` of the integral as a list of Python floats (n)."""
        raw = [s + self.eps3 for s in integral]
        top = max(raw)
        return [r / top for r in raw]

    def matrix(self) -> FloatArray:
        """Return Φ3, shape (n, n) [-]."""
        return np.diag(self.weights())
