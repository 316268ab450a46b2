"""The methods by name, and building one from MethodSettings."""

from __future__ import annotations

from collections.abc import Callable

from core.controller import ServoController
from core.exceptions import UnknownMethodError
from core.methods.adaptive_gradient_projection import AdaptiveGradientProjection
from core.methods.adaptive_pinv import AdaptivePseudoInverse
from core.methods.adaptive_wln import AdaptiveWeightedLeastNorm
from core.methods.adaptive_wpinv import AdaptiveWeightedPseudoInverse
from core.methods.base import Method
from core.methods.calibrated_ibvs import CalibratedIBVS
from core.methods.settings import MethodSettings
from core.validation import as_array

DEFAULT_METHOD = "adaptive_wpinv"
"""The paper's method, the default everywhere."""


def _wpinv(s: MethodSettings) -> Method:
    ctl = ServoController(
        s.estimator(),
        gain=s.gain,
        alpha=s.alpha,
        joint_ranges_deg=s.joint_ranges_deg,
        eps2=s.eps2,
        eps3=s.eps3,
        epsilon=s.epsilon,
        phi2_cap=s.phi2_cap,
        strict_limits=s.strict_limits,
        max_step_deg=s.max_step_deg,
        feedforward=s.feedforward,
    )
    return AdaptiveWeightedPseudoInverse(ctl)


def _pinv(s: MethodSettings) -> Method:
    return AdaptivePseudoInverse(
        s.estimator(),
        gain=s.gain,
        joint_ranges_deg=s.joint_ranges_deg,
        feedforward=s.feedforward,
        max_step_deg=s.max_step_deg,
    )


def _gradient_projection(s: MethodSettings) -> Method:
    return AdaptiveGradientProjection(
        s.estimator(),
        k_H_deg2=s.k_H_deg2,
        gain=s.gain,
        joint_ranges_deg=s.joint_ranges_deg,
        feedforward=s.feedforward,
        max_step_deg=s.max_step_deg,
    )


def _wln(s: MethodSettings) -> Method:
    return AdaptiveWeightedLeastNorm(
        s.estimator(),
        cap=s.wln_cap,
        gain=s.gain,
        joint_ranges_deg=s.joint_ranges_deg,
        feedforward=s.feedforward,
        max_step_deg=s.max_step_deg,
    )


def _ibvs(s: MethodSettings) -> Method:
    m, n = as_array(s.J0, "J0", (None, None)).shape
    return CalibratedIBVS(
        m,
        n,
        gain=s.gain,
        joint_ranges_deg=s.joint_ranges_deg,
        feedforward=s.feedforward,
        max_step_deg=s.max_step_deg,
    )


METHODS: dict[str, tuple[type[Method], Callable[[MethodSettings], Method]]] = {
    AdaptiveWeightedPseudoInverse.name: (AdaptiveWeightedPseudoInverse, _wpinv),
    AdaptivePseudoInverse.name: (AdaptivePseudoInverse, _pinv),
    AdaptiveGradientProjection.name: (AdaptiveGradientProjection, _gradient_projection),
    AdaptiveWeightedLeastNorm.name: (AdaptiveWeightedLeastNorm, _wln),
    CalibratedIBVS.name: (CalibratedIBVS, _ibvs),
}
"""name → (class, builder), in the order tables list them (the paper's first)."""


def method_names() -> tuple[str, ...]:
    """The registered names, the paper's first."""
    return tuple(METHODS)


def method_class(name: str) -> type[Method]:
    """The class registered as ``name``.

    Raises:
        UnknownMethodError: no such method (the message lists the known ones).
    """
    try:
        return METHODS[name][0]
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
    method_class(name)
    return METHODS[name][1](settings)
