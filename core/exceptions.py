"""Named exceptions of the method core; every message names the offending field."""


class CoreError(ValueError):
    """Base class of every error raised by :mod:`core`."""


class InvalidParameterError(CoreError):
    """A parameter has an invalid value (non-positive gain, ρ ≤ 0, α < 0, λ ∉ (0, 1], ...)."""


class ShapeError(CoreError):
    """An array has the wrong shape."""


class NonFiniteError(CoreError):
    """An array or scalar holds NaN or ±inf."""


class JointRangeError(CoreError):
    """A joint range is malformed (min ≥ max, non-finite bound)."""


class NumericalError(NonFiniteError):
    """The loop produced a non-finite or runaway quantity (e.g. a diverged Ĵ)."""


class MissingInputError(CoreError):
    """A step needs an input the caller did not hand in (e.g. x_d(k+1), the true Jacobian)."""


class UnknownMethodError(InvalidParameterError):
    """No control method is registered under the requested name."""
