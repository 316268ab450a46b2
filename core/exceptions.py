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
