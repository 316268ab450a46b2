"""Baselines that share the paper's on-line Jacobian estimate Ĵ (eq. 3)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Self, Unpack

import numpy as np

from core.estimator import JacobianEstimator
from core.methods.least_norm import LeastNormMethod, LeastNormOptions
from core.validation import FloatArray

if TYPE_CHECKING:
    from core.methods.settings import MethodSettings


class AdaptiveMethod(LeastNormMethod):
    """A :class:`LeastNormMethod` over the estimate Ĵ, updated each step with eq. (3).

    At step k > 0 the estimator learns from ``Δx = x(k) − x(k−1)`` and the displacement
    sent in step k−1 (see :meth:`replace_last_command`), exactly as the paper's
    controller does; step 0 uses Ĵ(0).

    Args:
        estimator: the Jacobian estimator (holds Ĵ(0), ρ, W, mode).
        options: gain, joint_ranges_deg, feedforward, max_step_deg: see
            :class:`LeastNormMethod`.
    """

    def __init__(self, estimator: JacobianEstimator, **options: Unpack[LeastNormOptions]) -> None:
        m, n = estimator.shape
        super().__init__(m, n, **options)
        self.estimator = estimator

    @classmethod
    def from_settings(cls, settings: MethodSettings) -> Self:
        """The method over a fresh estimator of ``settings``, with its options."""
        return cls(settings.estimator(), **settings.options(cls.settings))

    def _jacobian(self, x: FloatArray, true_jacobian: FloatArray | None) -> FloatArray:
        if self._prev_x is None:
            return np.array(self.estimator.J)
        return self.estimator._update(x - self._prev_x, self._prev_u).copy()

    @property
    def estimate(self) -> FloatArray:
        """The current estimate Ĵ, shape (m, n) [px/deg] (a copy)."""
        return np.array(self.estimator.J)

    def reset(self) -> None:
        """Restart: Ĵ back to Ĵ(0), no history."""
        self.estimator.reset()
        super().reset()
