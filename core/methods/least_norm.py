"""The shared step ``u = J#(J, Φ) (−K e + Δx_d) + u_null`` of the baseline methods."""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import TYPE_CHECKING, Self, TypedDict

import numpy as np
from numpy.typing import ArrayLike

from core.controller import validate_gain
from core.exceptions import InvalidParameterError, NumericalError
from core.methods.base import Method, checked_ranges
from core.potentials.joint_range import JointRange
from core.pseudo_inverse import _weighted_pseudo_inverse, weighted_pseudo_inverse
from core.records import (
    CheckedObservation,
    Observation,
    StepRecord,
    assemble,
    check_observation,
)
from core.validation import FloatArray, as_array, frozen, positive_scalar

if TYPE_CHECKING:
    from core.methods.settings import MethodSettings


class LeastNormOptions(TypedDict, total=False):
    """The options every method takes besides its Jacobian (see :class:`LeastNormMethod`).

    The paper's :class:`~core.controller.ServoController` takes them under the same names,
    and so do the :class:`~core.methods.MethodSettings` fields they are built from.
    """

    gain: float | ArrayLike
    joint_ranges_deg: Sequence[JointRange] | None
    feedforward: bool
    max_step_deg: float


class LeastNormMethod(Method):
    """A method whose step is a (weighted) least-norm solution plus a null-space motion.

    Each step:

        v = −K e(k)                                  [px]
        v ← v + (x_d(k+1) − x_d(k))                  (with ``feedforward``)
        u = J#(J, Φ) v + u_null                      [deg]

    where J (:meth:`_jacobian`), Φ (:meth:`_weight`, default I) and u_null
    (:meth:`_null_motion`, default none) are what the subclasses define. ``J#`` is
    :func:`~core.pseudo_inverse.weighted_pseudo_inverse` (damped near a singularity).

    Args:
        m: number of features; n: number of controlled joints.
        gain: K, scalar > 0 or (m, m) positive definite [-].
        joint_ranges_deg: per controlled joint (min, max) [deg] or ``None``.
        feedforward: add ``J#·(x_d(k+1) − x_d(k))`` (needs ``Observation.next_target_px``).
        max_step_deg: a command larger than this [deg] is treated as divergence.
    """

    def __init__(
        self,
        m: int,
        n: int,
        *,
        gain: float | ArrayLike = 0.05,
        joint_ranges_deg: Sequence[JointRange] | None = None,
        feedforward: bool = False,
        max_step_deg: float = 90.0,
    ) -> None:
        self.m, self.n = int(m), int(n)
        self._K = validate_gain(gain, self.m)
        self.joint_ranges_deg = checked_ranges(joint_ranges_deg, self.n)
        self._feedforward = bool(feedforward)
        self.max_step_deg = positive_scalar(max_step_deg, "max_step_deg")
        self._k = 0
        self._prev_x: FloatArray | None = None
        self._prev_u = np.zeros(self.n)
        # J# of the checked inputs; m > n goes through the public checks (a ShapeError)
        self._pinv = _weighted_pseudo_inverse if self.m <= self.n else weighted_pseudo_inverse

    @classmethod
    def from_settings(cls, settings: MethodSettings) -> Self:
        """The method with (m, n) of ``settings.J0`` and the options of ``settings``."""
        m, n = as_array(settings.J0, "J0", (None, None)).shape
        return cls(m, n, **settings.options(cls.settings))

    # --- what subclasses define ------------------------------------------------------
    @abc.abstractmethod
    def _jacobian(self, x: FloatArray, true_jacobian: FloatArray | None) -> FloatArray:
        """The Jacobian of this step, shape (m, n) [px/deg] (may update an estimate)."""

    def _weight(self, J: FloatArray, obs: CheckedObservation) -> FloatArray:
        """Φ of the least-norm solution, shape (n, n), symmetric positive definite."""
        return np.eye(self.n)

    def _null_motion(
        self, J: FloatArray, j_pinv: FloatArray, obs: CheckedObservation
    ) -> FloatArray | None:
        """An extra motion u_null, shape (n,) [deg], or ``None``."""
        return None

    def _committed(self, obs: CheckedObservation) -> None:
        """Called once a step has succeeded (e.g. to keep θ(k) for the next one)."""

    def _restart(self) -> None:
        """Reset the subclass's own state."""

    # --- the interface -----------------------------------------------------------------
    @property
    def gain(self) -> FloatArray:
        """K, shape (m, m) [-] (a copy)."""
        return self._K.copy()

    def set_gain(self, gain: float | ArrayLike) -> None:
        """Change K (validated; the old value is kept on error)."""
        self._K = validate_gain(gain, self.m)

    def set_joint_ranges(self, ranges_deg: Sequence[JointRange]) -> None:
        """Change the joint ranges, one per controlled joint [deg]."""
        self.joint_ranges_deg = checked_ranges(ranges_deg, self.n)

    def replace_last_command(self, u_deg: ArrayLike) -> None:
        """Record the displacement actually sent in the last step, shape (n,) [deg]."""
        if self._k == 0:
            raise InvalidParameterError("u_deg: no step has been taken yet")
        self._prev_u = as_array(u_deg, "u_deg", (self.n,))

    def reset(self) -> None:
        """Restart: no history (and the subclass's own state reset)."""
        self._k = 0
        self._prev_x = None
        self._prev_u = np.zeros(self.n)
        self._restart()

    def step(self, obs: Observation, *, true_jacobian: ArrayLike | None = None) -> StepRecord:
        """Run one control period (see :class:`LeastNormMethod` and :meth:`Method.step`)."""
        true_J = self._true_jacobian(true_jacobian)
        c = check_observation(obs, self.m, self.n, need_next_target=self.feedforward)
        J = self._jacobian(c.x, true_J)
        if not np.isfinite(J).all():
            raise NumericalError(f"jhat: the Jacobian diverged ({J.tolist()})")
        phi = self._weight(J, c)
        j_pinv = self._pinv(J, phi)
        e = c.x - c.xd
        u = j_pinv @ -(self._K @ e)
        u_ff: FloatArray | None = None
        if c.xd_next is not None:
            u_ff = j_pinv @ (c.xd_next - c.xd)
            u = u + u_ff
        u_null = self._null_motion(J, j_pinv, c)
        if u_null is not None:
            u = u + u_null
        if not np.isfinite(u).all() or np.abs(u).max() > self.max_step_deg:
            raise NumericalError(
                f"u_deg: command {u.tolist()} is non-finite or exceeds "
                f"max_step_deg={self.max_step_deg}"
            )
        record = assemble(
            StepRecord,
            {
                "k": self._k,
                "x_px": frozen(c.x),
                "xd_px": frozen(c.xd),
                "e_px": frozen(e),
                "jhat": frozen(np.array(J)),
                "phi1": None,
                "phi2": None,
                "phi3": None,
                "phi": frozen(phi),
                "j_pinv": frozen(j_pinv),
                "u_deg": frozen(u.copy()),
                "limit_scale": 1.0,
                "clamped": (),
                "method": self.name,
                "oracle": self.oracle,
                "u_ff_deg": None if u_ff is None else frozen(u_ff),
                "u_null_deg": None if u_null is None else frozen(np.array(u_null)),
            },
        )
        self._committed(c)
        self._prev_x = c.x
        self._prev_u = u
        self._k += 1
        return record
