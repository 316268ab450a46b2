"""Control methods behind one interface: the paper's and the baselines it is compared to.

=================================  ==============================================
``adaptive_wpinv`` (default)       the paper: ``u = −J#(Ĵ, Φ) K e``, Φ = Σ α_i Φ_i + εI
``adaptive_pinv``                  the same Ĵ, Φ = I: ``u = −Ĵ⁺ K e``
``adaptive_gradient_projection``   ``u = −Ĵ⁺ K e − k_H (I − Ĵ⁺Ĵ) ∇H`` (Liégeois 1977)
``adaptive_wln``                   Chan–Dubey weighted least norm over Ĵ (1995)
``calibrated_ibvs`` (oracle)       ``u = −J⁺ K e`` with the true Jacobian J
=================================  ==============================================

Every method takes the option ``feedforward`` (add ``J#·(x_d(k+1) − x_d(k))``).
Equations, sources and our choices: docs/METHOD.md §Baselines.
"""

from core.methods.adaptive import AdaptiveMethod
from core.methods.adaptive_gradient_projection import AdaptiveGradientProjection
from core.methods.adaptive_pinv import AdaptivePseudoInverse
from core.methods.adaptive_wln import AdaptiveWeightedLeastNorm
from core.methods.adaptive_wpinv import AdaptiveWeightedPseudoInverse
from core.methods.base import Method
from core.methods.calibrated_ibvs import CalibratedIBVS
from core.methods.least_norm import LeastNormMethod
from core.methods.registry import (
    DEFAULT_METHOD,
    METHODS,
    make_method,
    method_class,
    method_names,
)
from core.methods.settings import MethodSettings

__all__ = [
    "DEFAULT_METHOD",
    "METHODS",
    "AdaptiveGradientProjection",
    "AdaptiveMethod",
    "AdaptivePseudoInverse",
    "AdaptiveWeightedLeastNorm",
    "AdaptiveWeightedPseudoInverse",
    "CalibratedIBVS",
    "LeastNormMethod",
    "Method",
    "MethodSettings",
    "make_method",
    "method_class",
    "method_names",
]
