"""Weighted pseudo-inverse ``J# = Φ⁻¹ Ĵᵀ (Ĵ Φ⁻¹ Ĵᵀ)⁻¹``, eq. (6)."""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import InvalidParameterError, NumericalError, ShapeError
from core.validation import FloatArray, as_array, positive_scalar

DEFAULT_SIGMA_MIN = 1e-6
"""Singular value of ``Ĵ Φ^{-1/2}`` below which damping starts (units of Ĵ·Φ^{-1/2})."""

DEFAULT_RCOND = 1e-12
"""Singular values below this fraction of the largest are exactly zero (rank deficiency)."""

_NORMAL_SQUARE = (1e-290, 1e290)
"""Squared norms of a row in which neither the square nor the root under- or overflows."""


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

    A diagonal Φ (every baseline's, and the paper's with α1 = 0) needs no
    eigen-decomposition: ``S`` is ``diag(1/√φ)``, exactly what ``eigh`` gives; with one
    feature row, ``A``'s SVD is then taken in closed form (σ = |a|, v = a/σ), which
    differs from LAPACK's in the last bits only.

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
    return _weighted_pseudo_inverse(Ja, 0.5 * (P + P.T), sig_min, delta, cut)


def _weighted_pseudo_inverse(
    Ja: FloatArray,
    P: FloatArray,
    sig_min: float = DEFAULT_SIGMA_MIN,
    delta: float = DEFAULT_SIGMA_MIN,
    cut: float = DEFAULT_RCOND,
) -> FloatArray:
    """:func:`weighted_pseudo_inverse` of checked inputs: ``Ja`` (m, n) with m ≤ n and
    ``P`` (n, n) exactly symmetric, both float64 and finite; the parameters > 0.

    The checks are the caller's (a controller whose shapes are fixed and whose Φ is
    symmetric by construction); the errors of the computation itself (Φ not positive
    definite, an overflow) are raised as by :func:`weighted_pseudo_inverse`. A Φ without
    off-diagonal entries goes to :func:`_weighted_pseudo_inverse_diag`.
    """
    diagonal = np.diagonal(P)
    if np.count_nonzero(P) == np.count_nonzero(diagonal):  # no off-diagonal entry
        return _weighted_pseudo_inverse_diag(Ja, diagonal.copy(), sig_min, delta, cut)
    lam, V = np.linalg.eigh(P)
    if lam.min() <= 0.0:
        raise _not_positive_definite(float(lam.min()))
    S = (V / np.sqrt(lam)) @ V.T
    with np.errstate(over="ignore", invalid="ignore"):
        A = Ja @ S
    return S @ _damped_pinv(A, Ja, sig_min, delta, cut)


def _weighted_pseudo_inverse_diag(
    Ja: FloatArray,
    phi: FloatArray,
    sig_min: float = DEFAULT_SIGMA_MIN,
    delta: float = DEFAULT_SIGMA_MIN,
    cut: float = DEFAULT_RCOND,
) -> FloatArray:
    """:func:`_weighted_pseudo_inverse` of a diagonal Φ = diag(``phi``), shape (n,).

    The same numbers without the eigen-decomposition: for a diagonal Φ, ``eigh`` gives
    its diagonal and a signed permutation, so ``S = Φ^{-1/2}`` is exactly
    ``diag(1/√φ)``, ``Ĵ S`` exactly the columns of Ĵ scaled by it and ``S X`` the rows
    of X (every other term of those products is an exact zero).
    """
    if phi.min() <= 0.0:
        raise _not_positive_definite(float(phi.min()))
    s = 1.0 / np.sqrt(phi)
    with np.errstate(over="ignore", invalid="ignore"):
        A = Ja * s
    return s[:, None] * _damped_pinv(A, Ja, sig_min, delta, cut, quick=True)


def _not_positive_definite(smallest: float) -> InvalidParameterError:
    return InvalidParameterError(
        f"Phi: must be positive definite, smallest eigenvalue {smallest:.3g} (add a regulariser εI)"
    )


def _damped_pinv(
    A: FloatArray,
    Ja: FloatArray,
    sig_min: float,
    delta: float,
    cut: float,
    *,
    quick: bool = False,
) -> FloatArray:
    """The rank-cut, damped pseudo-inverse of ``A = Ĵ Φ^{-1/2}`` (``Ja``: Ĵ, for the
    messages).

    ``quick``: a one-row ``A`` is inverted in the closed form of its SVD (the same
    rank cut and damping), which differs from LAPACK's SVD in the last bits only: for a
    diagonal Φ, whose ``S`` scales those bits without mixing them.
    """
    if not np.isfinite(A).all():  # overflow: the SVD would be NaN and the cut drop it all
        raise NumericalError(f"J: Ĵ·Φ^(-1/2) overflows to {A.tolist()} (J = {Ja.tolist()})")
    if quick and A.shape[0] == 1:  # one row a: its SVD is σ = |a|, v = a / σ (U = 1)
        a = A[0]
        ss = float(a @ a)
        if _NORMAL_SQUARE[0] < ss < _NORMAL_SQUARE[1]:  # else the SVD (no under/overflow)
            sigma = math.sqrt(ss)
            if not sigma > cut * sigma:
                return np.zeros((A.shape[1], 1))
            if sigma < sig_min:
                inv = sigma / (sigma**2 + (1.0 - (sigma / sig_min) ** 2) * delta**2)
            else:
                inv = 1.0 / sigma
            return ((a / sigma) * inv)[:, None]
    U, sv, Vt = np.linalg.svd(A, full_matrices=False)
    if not np.isfinite(sv).all():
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
    return (Vt.T * inv_sv) @ U.T
