"""On-line estimation of the image Jacobian, eq. (3) of Ishida, Hosoda and Asada."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import InvalidParameterError, ShapeError
from core.validation import FloatArray, as_array, positive_scalar

EstimatorMode = Literal["broyden", "rls"]


class JacobianEstimator:
    """Row-wise estimate ``Ĵ`` of the image Jacobian, updated once per sample.

    Eq. (3): for every feature row i,

        ĵ_i(k+1) = ĵ_i(k) + (Δx − Ĵ(k) u(k))_i / (ρ_i + uᵀ W_i u) · W_i u

    where ``Δx = x(k+1) − x(k)`` [px] and ``u(k)`` [deg] is the joint displacement
    commanded in that sample, so ``Ĵ`` is in [px/deg].

    Modes:
        ``broyden``: ``W_i`` fixed (default ``I``, the paper's experiment).
        ``rls``: ``W_i`` is a covariance ``P_i`` updated with forgetting factor λ
            (recursive least squares): ``P ← (P − P u uᵀ P / (λ + uᵀ P u)) / λ``,
            with gain ``P u / (λ + uᵀ P u)`` (ρ is not used: λ keeps it finite).
            The trace of ``P_i`` is capped at ``p_max`` to avoid wind-up when
            ``u`` stops exciting.

    Args:
        J0: initial estimate, shape (m, n) [px/deg].
        rho: ρ_i > 0, scalar or shape (m,) [deg²].
        W: fixed weight, shape (n, n) or (m, n, n), symmetric positive
            semi-definite; default identity. In ``rls`` mode it is the initial
            covariance ``P_i(0)``.
        mode: ``"broyden"`` or ``"rls"``.
        forgetting: λ ∈ (0, 1], used in ``rls`` mode.
        p_max: cap of trace(P_i) in ``rls`` mode.
    """

    def __init__(
        self,
        J0: ArrayLike,
        *,
        rho: float | Sequence[float] = 0.5,
        W: ArrayLike | None = None,
        mode: EstimatorMode = "broyden",
        forgetting: float = 1.0,
        p_max: float = 1e6,
    ) -> None:
        J = as_array(J0, "J0", (None, None))
        m, n = J.shape
        if m < 1 or n < 1:
            raise ShapeError(f"J0: needs at least one row and one column, got {J.shape}")
        self._m, self._n = m, n
        rho_arr = as_array(rho, "rho")
        if rho_arr.ndim == 0:
            rho_arr = np.full(m, float(rho_arr))
        elif rho_arr.shape != (m,):
            raise ShapeError(f"rho: expected a scalar or shape ({m},), got {rho_arr.shape}")
        if np.any(rho_arr <= 0):
            raise InvalidParameterError(f"rho: every ρ_i must be > 0, got {rho_arr.tolist()}")
        self._rho = rho_arr
        if mode not in ("broyden", "rls"):
            raise InvalidParameterError(f"mode: must be 'broyden' or 'rls', got {mode!r}")
        self._mode: EstimatorMode = mode
        lam = positive_scalar(forgetting, "forgetting")
        if lam > 1.0:
            raise InvalidParameterError(f"forgetting: λ must lie in (0, 1], got {lam}")
        self._lambda = lam
        self._p_max = positive_scalar(p_max, "p_max")
        self._W0 = self._weights(W)
        self._plain = mode == "broyden" and bool(np.all(np.eye(n) == self._W0))
        self._J0 = J.copy()
        self.reset()

    def _weights(self, W: ArrayLike | None) -> FloatArray:
        m, n = self._m, self._n
        if W is None:
            return np.repeat(np.eye(n)[None], m, axis=0)
        w = as_array(W, "W")
        if w.shape == (n, n):
            w = np.repeat(w[None], m, axis=0)
        elif w.shape != (m, n, n):
            raise ShapeError(f"W: expected shape ({n}, {n}) or ({m}, {n}, {n}), got {w.shape}")
        for i in range(m):
            if not np.allclose(w[i], w[i].T, atol=1e-12):
                raise InvalidParameterError(f"W: W_{i + 1} must be symmetric")
            if np.linalg.eigvalsh(w[i]).min() < -1e-12:
                raise InvalidParameterError(f"W: W_{i + 1} must be positive semi-definite")
        return w

    @property
    def shape(self) -> tuple[int, int]:
        """(m, n): features × joints."""
        return (self._m, self._n)

    @property
    def J(self) -> FloatArray:
        """Current estimate ``Ĵ``, shape (m, n) [px/deg] (a read-only view)."""
        view = self._J.view()
        view.setflags(write=False)
        return view

    @property
    def mode(self) -> EstimatorMode:
        """``"broyden"`` or ``"rls"``."""
        return self._mode

    def reset(self, J0: ArrayLike | None = None) -> None:
        """Restart from ``J0`` (default: the constructor's), shape (m, n) [px/deg]."""
        if J0 is not None:
            self._J0 = as_array(J0, "J0", (self._m, self._n))
        self._J = self._J0.copy()
        self._W = self._W0.copy()

    def update(self, dx: ArrayLike, u: ArrayLike) -> FloatArray:
        """Apply eq. (3) with one sample and return the new ``Ĵ``.

        Args:
            dx: observed feature change ``x(k+1) − x(k)``, shape (m,) [px].
            u: commanded joint displacement ``u(k)``, shape (n,) [deg].

        Returns:
            ``Ĵ(k+1)``, shape (m, n) [px/deg] (a copy).
        """
        dx_a = as_array(dx, "dx", (self._m,))
        u_a = as_array(u, "u", (self._n,))
        self._update(dx_a, u_a)
        return self._J.copy()

    def _update_one_row(self, dx: float, u: list[float]) -> list[float]:
        """Eq. (3) for a one-row Broyden estimate with W = I, in Python floats.

        The same operations in the same order as :meth:`_update`'s; returns the updated
        row (n) and leaves Ĵ as it is (the caller stores it). ``dx`` [px], ``u`` (n) [deg].
        """
        J = self._J[0].tolist()
        ju = sum(j * v for j, v in zip(J, u, strict=True))
        r = (dx - ju) / (self._rho.item(0) + sum(v * v for v in u))
        return [j + r * v for j, v in zip(J, u, strict=True)]

    def _update(self, dx: FloatArray, u: FloatArray) -> FloatArray:
        """:meth:`update` of checked inputs (float64, shapes (m,) and (n,), finite).

        Returns the estimate itself (not a copy): the caller must not modify it.
        """
        u_a = u
        residual = dx - self._J @ u_a
        if self._plain:  # Broyden with W_i = I: W_i u = u for every row, one update
            uWu = float(u_a @ u_a)
            self._J += (residual / (self._rho + uWu))[:, None] * u_a
            return self._J
        for i in range(self._m):
            Wu = self._W[i] @ u_a
            uWu = float(u_a @ Wu)
            if self._mode == "broyden":
                self._J[i] += residual[i] / (self._rho[i] + uWu) * Wu
            else:
                denom = self._lambda + uWu
                self._J[i] += residual[i] / denom * Wu
                P = (self._W[i] - np.outer(Wu, Wu) / denom) / self._lambda
                P = 0.5 * (P + P.T)
                trace = float(np.trace(P))
                if trace > self._p_max:
                    P *= self._p_max / trace
                self._W[i] = P
        return self._J
