"""MethodSettings: every parameter any method takes, in the controller's units."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

from numpy.typing import ArrayLike

from core.estimator import EstimatorMode, JacobianEstimator
from core.methods.least_norm import LeastNormOptions
from core.potentials.joint_range import JointRange

COMMON_OPTIONS: tuple[str, ...] = tuple(LeastNormOptions.__annotations__)
"""The fields every method takes, under the same names as its keyword arguments."""


@dataclass(frozen=True, eq=False)
class MethodSettings:
    """What :func:`~core.methods.registry.make_method` builds a method from.

    A method reads the fields it uses and ignores the others (e.g. ``alpha`` means
    nothing to ``adaptive_pinv``; the oracle ``calibrated_ibvs`` uses ``J0`` only for
    the shape (m, n)).

    Attributes:
        J0: initial estimate Ĵ(0), shape (m, n) [px/deg].
        gain: K, scalar > 0 or (m, m) positive definite [-].
        joint_ranges_deg: per controlled joint (min, max) [deg] or ``None``.
        feedforward: add ``J#·(x_d(k+1) − x_d(k))`` (every method).
        max_step_deg: a command larger than this is treated as divergence [deg].
        rho: ρ of eq. (3), scalar or shape (m,) [deg²].
        W: estimator weight, shape (n, n) or (m, n, n), or ``None`` for I [-].
        estimator_mode: ``"broyden"`` (the paper's) or ``"rls"``.
        forgetting: λ of the rls mode, in (0, 1] [-].
        alpha: (α1, α2, α3) of eq. (13) (adaptive_wpinv).
        eps2: ε2 of Φ2 [1/deg²] (adaptive_wpinv).
        eps3: ε3 of Φ3 [N²·m²·s] (adaptive_wpinv).
        epsilon: regulariser ε of Φ [-] (adaptive_wpinv).
        phi2_cap: largest Φ2 weight [1/deg²] (adaptive_wpinv).
        strict_limits: strict-limit mode (adaptive_wpinv only).
        k_H_deg2: gain of the null-space descent [deg² per period]
            (adaptive_gradient_projection).
        wln_cap: largest Chan–Dubey weight, > 1 [-] (adaptive_wln).
    """

    J0: ArrayLike
    gain: float | ArrayLike = 0.05
    joint_ranges_deg: Sequence[JointRange] | None = None
    feedforward: bool = False
    max_step_deg: float = 90.0
    rho: float | Sequence[float] = 0.5
    W: ArrayLike | None = None
    estimator_mode: EstimatorMode = "broyden"
    forgetting: float = 1.0
    alpha: Sequence[float] = field(default=(1.0, 0.0, 0.0))
    eps2: float = 1e-3
    eps3: float = 1e-6
    epsilon: float = 1e-9
    phi2_cap: float = 1e6
    strict_limits: bool = False
    k_H_deg2: float = 5.0
    wln_cap: float = 1e6

    def estimator(self) -> JacobianEstimator:
        """A fresh estimator from J0, rho, W, estimator_mode and forgetting."""
        return JacobianEstimator(
            self.J0,
            rho=self.rho,
            W=self.W,
            mode=self.estimator_mode,
            forgetting=self.forgetting,
        )

    def options(self, names: Sequence[str] = ()) -> dict[str, Any]:
        """The :data:`COMMON_OPTIONS` and the fields ``names``, as keyword arguments."""
        return {name: getattr(self, name) for name in (*COMMON_OPTIONS, *names)}
