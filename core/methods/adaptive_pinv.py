"""adaptive_pinv: the paper's estimator with Φ = I, the plain least-norm pseudo-inverse."""

from __future__ import annotations

from typing import ClassVar

from core.methods.adaptive import AdaptiveMethod


class AdaptivePseudoInverse(AdaptiveMethod):
    """``u = Ĵ⁺ (−K e)``: resolved-rate control over the estimate Ĵ, no secondary goal.

    Φ = I, so J# is the Moore–Penrose pseudo-inverse Ĵ⁺ = Ĵᵀ(ĴĴᵀ)⁻¹ (damped near a
    singularity): of all the displacements that give the commanded feature change,
    the one of least Euclidean norm [deg]. Joint ranges and torques play no part.
    With ``feedforward``, ``u = Ĵ⁺ (−K e + x_d(k+1) − x_d(k))``.

    Source: D. E. Whitney, "Resolved motion rate control of manipulators and human
    prostheses", IEEE Trans. Man-Machine Systems 10(2), 47–53, 1969; the estimate Ĵ is
    eq. (3) of Ishida, Hosoda and Asada.
    """

    name: ClassVar[str] = "adaptive_pinv"
    title: ClassVar[str] = "adaptive pseudo-inverse (Φ = I)"
    reference: ClassVar[str] = "Whitney 1969 (least norm) over the estimated Ĵ"
