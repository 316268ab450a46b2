"""adaptive_wln: Chan and Dubey's weighted least-norm joint-limit avoidance over Ĵ."""

from __future__ import annotations

from collections.abc import Sequence
from typing import ClassVar, Unpack

from core.estimator import JacobianEstimator
from core.methods.adaptive import AdaptiveMethod
from core.methods.least_norm import LeastNormOptions
from core.potentials.chan_dubey import ChanDubeyCriterion
from core.potentials.joint_range import JointRange
from core.records import CheckedObservation
from core.validation import FloatArray


class AdaptiveWeightedLeastNorm(AdaptiveMethod):
    """``u = W⁻¹Ĵᵀ(Ĵ W⁻¹ Ĵᵀ)⁻¹ (−K e)``, W from the gradient of Chan–Dubey's criterion.

    W = diag(w_i) with ``w_i = 1 + |∂H/∂θ_i|`` while joint i moves toward a limit and
    1 while it moves away (:class:`~core.potentials.chan_dubey.ChanDubeyCriterion`,
    capped at ``wln_cap``). "Moving" compares the measured angles θ(k) and θ(k−1).
    It is the closest relative of the paper's Φ2: the same weighted pseudo-inverse,
    a weight that grows toward a limit only when the joint approaches it, but added to
    1 (the least norm) rather than to the other potentials, and unbounded at a limit.
    With ``feedforward`` the commanded change is ``−K e + x_d(k+1) − x_d(k)``.

    Source: T. F. Chan and R. V. Dubey, "A weighted least-norm solution based scheme
    for avoiding joint limits for redundant joint manipulators", IEEE Trans. Robotics
    and Automation 11(2), 286–292, 1995.

    Args:
        estimator: the Jacobian estimator.
        wln_cap: largest weight, > 1 [-] (the paper's weight is infinite at a limit).
        options: gain, joint_ranges_deg, feedforward, max_step_deg: see
            :class:`~core.methods.least_norm.LeastNormMethod`.
    """

    name: ClassVar[str] = "adaptive_wln"
    title: ClassVar[str] = "adaptive weighted least norm (Chan–Dubey)"
    reference: ClassVar[str] = "Chan & Dubey 1995, IEEE Trans. Robot. Autom. 11(2)"
    settings: ClassVar[tuple[str, ...]] = ("wln_cap",)

    def __init__(
        self,
        estimator: JacobianEstimator,
        *,
        wln_cap: float = 1e6,
        **options: Unpack[LeastNormOptions],
    ) -> None:
        super().__init__(estimator, **options)
        self.criterion = ChanDubeyCriterion(self.joint_ranges_deg, cap=wln_cap)
        self._prev_theta: FloatArray | None = None

    def set_joint_ranges(self, ranges_deg: Sequence[JointRange]) -> None:
        """Change the joint ranges (and the criterion with them) [deg]."""
        super().set_joint_ranges(ranges_deg)
        self.criterion = ChanDubeyCriterion(self.joint_ranges_deg, cap=self.criterion.cap)

    def _weight(self, J: FloatArray, obs: CheckedObservation) -> FloatArray:
        return self.criterion.matrix(obs.theta, self._prev_theta)

    def _committed(self, obs: CheckedObservation) -> None:
        self._prev_theta = obs.theta

    def _restart(self) -> None:
        self._prev_theta = None
