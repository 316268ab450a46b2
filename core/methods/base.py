"""The one interface of every control method: an Observation in, a StepRecord out."""

from __future__ import annotations

import abc
from collections.abc import Sequence
from typing import TYPE_CHECKING, ClassVar, Self

import numpy as np
from numpy.typing import ArrayLike

from core.exceptions import InvalidParameterError, MissingInputError, ShapeError
from core.potentials.joint_range import JointRange, validate_ranges
from core.records import Observation, StepRecord
from core.validation import FloatArray, as_array

if TYPE_CHECKING:
    from core.methods.settings import MethodSettings


class Method(abc.ABC):
    """A visual-servo control law: one :meth:`step` per control period.

    A method sees only what a real controller has (an :class:`Observation`). The one
    exception is an *oracle* (``oracle = True``): it is also handed the true image
    Jacobian, which a real uncalibrated controller does not know, so its results are
    a reference, never a competitor. Every other method refuses a true Jacobian.

    Class attributes:
        name: registry name, e.g. ``"adaptive_wpinv"``.
        title: short human label for tables and legends.
        reference: the published source of the law.
        oracle: True when :meth:`step` needs ``true_jacobian``.
        uses_alpha: True when (α1, α2, α3) mean something to the method.
        supports_strict_limits: True when strict-limit mode is available.
        settings: the :class:`~core.methods.MethodSettings` fields the method reads beyond
            the common ones (J0 and the estimator's, gain, joint ranges, feedforward,
            max_step_deg).

    Instance attributes:
        m, n: numbers of features and of controlled joints.
    """

    name: ClassVar[str]
    title: ClassVar[str]
    reference: ClassVar[str]
    oracle: ClassVar[bool] = False
    uses_alpha: ClassVar[bool] = False
    supports_strict_limits: ClassVar[bool] = False
    settings: ClassVar[tuple[str, ...]] = ()

    m: int
    n: int
    _feedforward: bool = False

    @classmethod
    @abc.abstractmethod
    def from_settings(cls, settings: MethodSettings) -> Self:
        """The method built from ``settings``: the common fields and those it names in
        :attr:`settings` (what :func:`~core.methods.registry.make_method` calls).

        Raises:
            CoreError: an invalid setting (the message names the field).
        """

    @property
    def feedforward(self) -> bool:
        """True when u includes ``J#·(x_d(k+1) − x_d(k))`` (needs ``next_target_px``)."""
        return self._feedforward

    @abc.abstractmethod
    def step(self, obs: Observation, *, true_jacobian: ArrayLike | None = None) -> StepRecord:
        """Run one control period and return the command record.

        Args:
            obs: what the controller sees this period.
            true_jacobian: the true image Jacobian, shape (m, n) [px/deg]: required by
                an oracle, refused by every other method.

        Raises:
            ShapeError, NonFiniteError: malformed input (state unchanged).
            MissingInputError: a needed input is missing (x_d(k+1) for feed-forward,
                ``true_jacobian`` for an oracle).
            InvalidParameterError: a true Jacobian handed to a method that is not an oracle.
            NumericalError: the Jacobian or the command became non-finite or runaway.
        """

    @abc.abstractmethod
    def reset(self) -> None:
        """Restart from the initial state (Ĵ(0), no history)."""

    @abc.abstractmethod
    def replace_last_command(self, u_deg: ArrayLike) -> None:
        """Record that the displacement actually sent, shape (n,) [deg], differs from u.

        E.g. a servo velocity limit clipped it; the next estimate uses what was sent.

        Raises:
            InvalidParameterError: no step has been taken yet.
        """

    @property
    def estimate(self) -> FloatArray | None:
        """The current estimate Ĵ, shape (m, n) [px/deg] (a copy); ``None`` for a method
        that keeps none (an oracle)."""
        return None

    @property
    @abc.abstractmethod
    def gain(self) -> FloatArray:
        """K, shape (m, m) [-] (a copy)."""

    @abc.abstractmethod
    def set_gain(self, gain: float | ArrayLike) -> None:
        """Change K (validated; the old value is kept on error)."""

    @abc.abstractmethod
    def set_joint_ranges(self, ranges_deg: Sequence[JointRange]) -> None:
        """Change the joint ranges, one (min, max) [deg] or ``None`` per controlled joint."""

    def set_alpha(self, alpha: Sequence[float] | ArrayLike) -> None:
        """Change (α1, α2, α3); only for a method with ``uses_alpha``.

        Raises:
            InvalidParameterError: the method has no α.
        """
        raise InvalidParameterError(f"alpha: the method {self.name!r} has no (α1, α2, α3)")

    @property
    def strict_limits(self) -> bool:
        """True while strict-limit mode is on (always False without support)."""
        return False

    @strict_limits.setter
    def strict_limits(self, on: bool) -> None:
        if on:
            raise InvalidParameterError(
                f"strict_limits: the method {self.name!r} has no strict-limit mode"
            )

    # --- helpers for subclasses ----------------------------------------------------
    def _true_jacobian(self, true_jacobian: ArrayLike | None) -> FloatArray | None:
        """Check the oracle contract: required by an oracle, refused otherwise."""
        if not self.oracle:
            if true_jacobian is not None:
                raise InvalidParameterError(
                    f"true_jacobian: the method {self.name!r} is not an oracle and must "
                    "not be handed the true Jacobian"
                )
            return None
        if true_jacobian is None:
            raise MissingInputError(
                f"true_jacobian: the oracle {self.name!r} needs the true image Jacobian"
            )
        return as_array(true_jacobian, "true_jacobian", (self.m, self.n))


def checked_ranges(ranges_deg: Sequence[JointRange] | None, n: int) -> list[JointRange]:
    """``ranges_deg`` validated for n joints (``None``: no joint has a range)."""
    ranges = [None] * n if ranges_deg is None else list(ranges_deg)
    if len(ranges) != n:
        raise ShapeError(f"joint_ranges_deg: expected {n} entries, got {len(ranges)}")
    return validate_ranges(ranges)


def null_space_projector(j_pinv: FloatArray, J: FloatArray) -> FloatArray:
    """I − J⁺J, shape (n, n), from J⁺ (n, m) and J (m, n)."""
    n = J.shape[1]
    return np.eye(n) - j_pinv @ J
