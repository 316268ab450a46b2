"""adaptive_wpinv: the paper's controller (ServoController) behind the Method interface."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike

from core.controller import ServoController
from core.methods.base import Method
from core.potentials.joint_range import JointRange
from core.records import Observation, StepRecord
from core.validation import FloatArray

if TYPE_CHECKING:
    from core.methods.settings import MethodSettings


class AdaptiveWeightedPseudoInverse(Method):
    """``u = −J#(Ĵ, Φ) K e`` with Φ = α1Φ1 + α2Φ2 + α3Φ3 + εI: Ishida, Hosoda and Asada.

    The estimate Ĵ (eq. 3), the potentials (eqs. 8–12), their sum (eq. 13) and the
    weighted pseudo-inverse (eq. 6) are those of :class:`~core.controller.ServoController`,
    which this class drives unchanged (same numbers, same strict-limit mode). With
    ``feedforward``, ``u = J# (−K e + x_d(k+1) − x_d(k))``.

    Source: K. Ishida, K. Hosoda and M. Asada, "Visual servoing utilizing kinematic
    redundancy" (the method of this repository, docs/METHOD.md).

    Args:
        controller: the paper's controller.
    """

    name: ClassVar[str] = "adaptive_wpinv"
    title: ClassVar[str] = "adaptive weighted pseudo-inverse (the paper)"
    reference: ClassVar[str] = "Ishida, Hosoda & Asada, eqs. (3), (6)–(13)"
    settings: ClassVar[tuple[str, ...]] = (
        "alpha",
        "eps2",
        "eps3",
        "epsilon",
        "phi2_cap",
        "strict_limits",
    )
    uses_alpha: ClassVar[bool] = True
    supports_strict_limits: ClassVar[bool] = True

    def __init__(self, controller: ServoController) -> None:
        self.controller = controller
        self.m, self.n = controller.m, controller.n

    @classmethod
    def from_settings(cls, settings: MethodSettings) -> Self:
        """The method over a :class:`ServoController` of ``settings`` (its own fields
        under the controller's names)."""
        return cls(ServoController(settings.estimator(), **settings.options(cls.settings)))

    @property
    def feedforward(self) -> bool:
        """True when u includes ``J#·(x_d(k+1) − x_d(k))``."""
        return self.controller.feedforward

    def step(self, obs: Observation, *, true_jacobian: ArrayLike | None = None) -> StepRecord:
        """One period of :meth:`ServoController.step` (a true Jacobian is refused)."""
        self._true_jacobian(true_jacobian)
        return self.controller.step(obs)

    @property
    def estimate(self) -> FloatArray:
        """The current estimate Ĵ, shape (m, n) [px/deg] (a copy)."""
        return np.array(self.controller.estimator.J)

    def reset(self) -> None:
        """Restart: Ĵ back to Ĵ(0), torque integral and history cleared."""
        self.controller.reset()

    def replace_last_command(self, u_deg: ArrayLike) -> None:
        """See :meth:`ServoController.replace_last_command`."""
        self.controller.replace_last_command(u_deg)

    @property
    def gain(self) -> FloatArray:
        """K, shape (m, m) [-] (a copy)."""
        return self.controller.gain

    def set_gain(self, gain: float | ArrayLike) -> None:
        """Change K (validated; the old value is kept on error)."""
        self.controller.set_gain(gain)

    def set_alpha(self, alpha: Sequence[float] | ArrayLike) -> None:
        """Change (α1, α2, α3) (validated; the old value is kept on error)."""
        self.controller.set_alpha(alpha)

    def set_joint_ranges(self, ranges_deg: Sequence[JointRange]) -> None:
        """Change the Φ2 ranges, one per controlled joint [deg]."""
        self.controller.set_joint_ranges(ranges_deg)

    @property
    def strict_limits(self) -> bool:
        """True while strict-limit mode is on."""
        return self.controller.strict_limits

    @strict_limits.setter
    def strict_limits(self, on: bool) -> None:
        self.controller.strict_limits = bool(on)
