"""Baselines that share the paper's on-line Jacobian estimate Ĵ (eq. 3)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike

from core.estimator import JacobianEstimator
from core.methods.least_norm import LeastNormMethod
from core.potentials.joint_range import JointRange
from core.validation import FloatArray


class AdaptiveMethod(LeastNormMethod):
    """A :class:`LeastNormMethod` over the estimate Ĵ, updated each step with eq. (3).

    At step k > 0 the estimator learns from ``Δx = x(k) − x(k−1)`` and the displacement
    sent in step k−1 (see :meth:`replace_last_command`), exactly as the paper's
    controller does; step 0 uses Ĵ(0).

    Args:
        estimator: the Jacobian estimator (holds Ĵ(0), ρ, W, mode).
        gain, joint_ranges_deg, feedforward, max_step_deg: see :class:`LeastNormMethod`.
    """

    def __init__(
        self,
        estimator: JacobianEstimator,
        *,
        gain: float | ArrayLike = 0.05,
        joint_ranges_deg: Sequence[JointRange] | None = None,
        feedforward: bool = False,
        max_step_deg: float = 90.0,
    ) -> None:
        m, n = estimator.shape
        super().__init__(
            m,
            n,
            gain=gain,
            joint_ranges_deg=joint_ranges_deg,
            feedforward=feedforward,
            max_step_deg=max_step_deg,
        )
        self.estimator = estimator

    def _jacobian(self, x: FloatArray, true_jacobian: FloatArray | None) -> FloatArray:
        if self._prev_x is None:
            return np.array(self.estimator.J)
        return self.estimator.update(x - self._prev_x, self._prev_u)

    @property
    def estimate(self) -> FloatArray:
        """The current estimate Ĵ, shape (m, n) [px/deg] (a copy)."""
        return np.array(self.estimator.J)

    def reset(self) -> None:
        """Restart: Ĵ back to Ĵ(0), no history."""
        self.estimator.reset()
        super().reset()
