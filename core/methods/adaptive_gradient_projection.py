"""adaptive_gradient_projection: Liégeois's null-space gradient projection over Ĵ."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, Unpack

from core.estimator import JacobianEstimator
from core.methods.adaptive import AdaptiveMethod
from core.methods.base import null_space_projector
from core.methods.least_norm import LeastNormOptions
from core.potentials.joint_range import JointRange
from core.potentials.liegeois import LiegeoisCriterion
from core.records import CheckedObservation
from core.validation import FloatArray, positive_scalar


class AdaptiveGradientProjection(AdaptiveMethod):
    """``u = Ĵ⁺(−K e) − k_H (I − Ĵ⁺Ĵ) ∇H(θ)``: the task, plus a descent on H in its null space.

    H is Liégeois's joint-range criterion (:class:`~core.potentials.liegeois.LiegeoisCriterion`),
    0 with every ranged joint in the middle of its range. The null-space term moves the
    joints toward the middles without changing the feature to first order (for the
    estimate Ĵ; for the true Jacobian only as far as Ĵ is right). Liégeois writes the
    secondary motion as ``z = α ∇H`` with α < 0 to minimise H: here k_H = −α ≥ 0.
    Units: H [-], ∇H [1/deg], so k_H is in [deg²] per control period and
    ``k_H ∇H`` in [deg]. With ``feedforward`` the task term is
    ``Ĵ⁺(−K e + x_d(k+1) − x_d(k))``.

    Source: A. Liégeois, "Automatic supervisory control of the configuration and
    behavior of multibody mechanisms", IEEE Trans. Systems, Man, and Cybernetics
    SMC-7(12), 868–871, 1977.

    Args:
        estimator: the Jacobian estimator.
        k_H_deg2: gain k_H ≥ 0 of the null-space descent [deg² per period].
        options: gain, joint_ranges_deg, feedforward, max_step_deg: see
            :class:`~core.methods.least_norm.LeastNormMethod`.
    """

    name: ClassVar[str] = "adaptive_gradient_projection"
    title: ClassVar[str] = "adaptive gradient projection (Liégeois)"
    reference: ClassVar[str] = "Liégeois 1977, IEEE Trans. SMC 7(12)"
    settings: ClassVar[tuple[str, ...]] = ("k_H_deg2",)

    def __init__(
        self,
        estimator: JacobianEstimator,
        *,
        k_H_deg2: float = 5.0,
        **options: Unpack[LeastNormOptions],
    ) -> None:
        super().__init__(estimator, **options)
        self.k_H_deg2 = positive_scalar(k_H_deg2, "k_H_deg2", allow_zero=True)
        self.criterion = LiegeoisCriterion(self.joint_ranges_deg)

    def set_joint_ranges(self, ranges_deg: Sequence[JointRange]) -> None:
        """Change the joint ranges (and H with them), one per controlled joint [deg]."""
        super().set_joint_ranges(ranges_deg)
        self.criterion = LiegeoisCriterion(self.joint_ranges_deg)

    def _null_motion(
        self, J: FloatArray, j_pinv: FloatArray, obs: CheckedObservation
    ) -> FloatArray | None:
        z = -self.k_H_deg2 * self.criterion.gradient(obs.theta)
        return null_space_projector(j_pinv, J) @ z
