"""The methods by name, and building one from MethodSettings."""

from __future__ import annotations

from core.exceptions import UnknownMethodError
from core.methods.adaptive_gradient_projection import AdaptiveGradientProjection
from core.methods.adaptive_pinv import AdaptivePseudoInverse
from core.methods.adaptive_wln import AdaptiveWeightedLeastNorm
from core.methods.adaptive_wpinv import AdaptiveWeightedPseudoInverse
from core.methods.base import Method
from core.methods.calibrated_ibvs import CalibratedIBVS
from core.methods.settings import MethodSettings

DEFAULT_METHOD = "adaptive_wpinv"
"""The paper's method, the default everywhere."""


METHODS: dict[str, type[Method]] = {
    cls.name: cls
    for cls in (
        AdaptiveWeightedPseudoInverse,
        AdaptivePseudoInverse,
        AdaptiveGradientProjection,
        AdaptiveWeightedLeastNorm,
        CalibratedIBVS,
    )
}
"""name → class, in the order tables list them (the paper's first); each class builds
itself from MethodSettings (``Method.from_settings``)."""


def method_names() -> tuple[str, ...]:
    """The registered names, the paper's first."""
    return tuple(METHODS)


def method_class(name: str) -> type[Method]:
    """The class registered as ``name``.

    Raises:
        UnknownMethodError: no such method (the message lists the known ones).
    """
    try:
        return METHODS[name]
    except KeyError:
        raise UnknownMethodError(
            f"method: unknown method {name!r}; use one of {', '.join(METHODS)}"
        ) from None


def make_method(name: str, settings: MethodSettings) -> Method:
    """Build the method ``name`` from ``settings``.

    Raises:
        UnknownMethodError: no such method.
        CoreError: an invalid setting (the message names the field).
    """
    return method_class(name).from_settings(settings)
