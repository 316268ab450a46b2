"""Weighted pseudo-inverse ``J# = Φ⁻¹ Ĵᵀ (Ĵ Φ⁻¹ Ĵᵀ)⁻¹``, eq. (6)."""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import InvalidParameterError, NumericalError, ShapeError
from core.validation import FloatArray, as_array, positive_scalar

DEFAULT_SIGMA_MIN = 1e-6
"""Singular value of ``Ĵ Φ^{-1/2}`` below which damping starts (units of Ĵ·Φ^{-1/2})."""

DEFAULT_RCOND = 1e-12
"""Singular values below this fraction of the largest are exactly zero (rank deficiency)."""


def weighted_pseudo_inverse(
    J: ArrayLike,
    Phi: ArrayLike,
    *,
    sigma_min: float = DEFAULT_SIGMA_MIN,
    damping: float | None = None,
    rcond: float = DEFAULT_RCOND,
) -> FloatArray:
    """Minimiser ``J#`` of ``θ̇ᵀ Φ θ̇`` subject to ``Ĵ θ̇ = ẋ`` (eq. 6).

    Computed without inverting ``Ĵ Φ⁻¹ Ĵᵀ``: with the eigen-decomposition
    ``Φ = V Λ Vᵀ`` and ``S = Φ^{-1/2} = V Λ^{-1/2} Vᵀ``, ``J# = S (Ĵ S)⁺``, and the
    pseudo-inverse of ``A = Ĵ S`` is taken from its SVD. This equals eq. (6)
    exactly when ``Ĵ Φ⁻¹ Ĵᵀ`` is well conditioned.

    Near a singularity (smallest singular value σ of ``A`` below ``sigma_min``)
    the SVD is damped (Maciejewski–Klein): each ``1/σ`` becomes
    ``σ / (σ² + δ²)`` with ``δ² = (1 − (σ_min_sv/sigma_min)²) · damping²``, so
    ``J#`` stays finite and continuous; ``Ĵ J#`` then differs from ``I`` along the
    near-singular direction only. ``damping`` defaults to ``sigma_min``.

    A rank-deficient ``Ĵ`` (e.g. two parallel feature rows) has singular values that
    are zero up to rounding (≈ 1e-16 of the largest); damping would turn each into a
    spurious gain of up to 1/(2δ). Singular values below ``rcond`` times the largest
    are therefore taken as exactly zero, as ``numpy.linalg.pinv`` does, and the
    damping rule applies to the others: the result is then the minimum Φ-norm
    least-squares solution. A full-rank ``Ĵ`` is not affected.

    Accuracy: rounding errors are amplified by cond(Φ); with ``Φ = Φ1 + εI`` and
    ε = 1e-9 the result agrees with ``Ĵ⁺`` to about 1e-7 (relative).

    Args:
        J: estimate ``Ĵ``, shape (m, n), m ≤ n [px/deg].
        Phi: weight Φ, shape (n, n), symmetric positive definite [-].
        sigma_min: damping threshold (> 0).
        damping: maximum damping δ (> 0); defaults to ``sigma_min``.
        rcond: relative cut-off of the rank (> 0).

    Returns:
        ``J#``, shape (n, m) [deg/px].

    Raises:
        ShapeError: wrong or inconsistent shapes.
        NonFiniteError: NaN/inf in ``J`` or ``Phi``.
        InvalidParameterError: ``Phi`` not symmetric or not positive definite.
        NumericalError: ``Ĵ Φ^{-1/2}`` overflows (e.g. an absurdly large ``Ĵ``); without
            this the NaN singular values would all be cut and ``J#`` silently be zero.
    """
    Ja = as_array(J, "J", (None, None))
    m, n = Ja.shape
    if m > n:
        raise ShapeError(f"J: needs m ≤ n (features ≤ joints), got shape {Ja.shape}")
    P = as_array(Phi, "Phi", (n, n))
    scale = max(1.0, float(np.abs(P).max()))
    if not np.allclose(P, P.T, rtol=1e-9, atol=1e-12 * scale):
        raise InvalidParameterError("Phi: must be symmetric")
    sig_min = positive_scalar(sigma_min, "sigma_min")
    delta = sig_min if damping is None else positive_scalar(damping, "damping")
    cut = positive_scalar(rcond, "rcond")
    lam, V = np.linalg.eigh(0.5 * (P + P.T))
    if lam.min() <= 0.0:
        raise InvalidParameterError(
            f"Phi: must be positive definite, smallest eigenvalue {lam.min():.3g} "
            "(add a regulariser εI)"
        )
    S = (V / np.sqrt(lam)) @ V.T
    with np.errstate(over="ignore", invalid="ignore"):
        A = Ja @ S
    if not np.all(np.isfinite(A)):  # overflow: the SVD would be NaN and the cut drop it all
        raise NumericalError(f"J: Ĵ·Φ^(-1/2) overflows to {A.tolist()} (J = {Ja.tolist()})")
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    if not np.all(np.isfinite(sv)):
        raise NumericalError(f"J: the singular values of Ĵ·Φ^(-1/2) are {sv.tolist()}")
    kept = sv > cut * sv.max() if sv.size else sv.astype(bool)
    if not kept.all():  # rank deficient: drop the null directions, damp the rest
        U, sv, Vt = U[:, kept], sv[kept], Vt[kept]
    smallest = float(sv.min()) if sv.size else 0.0
    if smallest < sig_min:
        d2 = (1.0 - (smallest / sig_min) ** 2) * delta**2
        inv_sv = sv / (sv**2 + d2)
    else:
        inv_sv = 1.0 / sv
    A_pinv = (Vt.T * inv_sv) @ U.T
    return S @ A_pinv
