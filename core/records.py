"""What a control method sees each period (Observation) and what it returns (StepRecord)."""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import Any, NamedTuple, TypeVar

import numpy as np

from core.exceptions import MissingInputError
from core.validation import FloatArray, as_vector, positive_scalar

_T = TypeVar("_T")

_FIELD_NAMES: dict[type, frozenset[str]] = {}


def assemble(cls: type[_T], values: dict[str, Any]) -> _T:
    """An instance of the frozen dataclass ``cls`` holding ``values``, one per field.

    The same object as ``cls(**values)``, made without the frozen ``__init__``'s
    per-field ``object.__setattr__`` (several µs for a record of 20 fields): the form of a
    loop that makes one record per control period. The values are taken as they are (no
    ``__post_init__``, no default).

    Raises:
        TypeError: ``values`` does not name every field of ``cls`` exactly once.
    """
    names = _FIELD_NAMES.get(cls)
    if names is None:
        names = _FIELD_NAMES[cls] = frozenset(f.name for f in fields(cls))  # type: ignore[arg-type]
    if values.keys() != names:
        want, got = sorted(names), sorted(values)
        raise TypeError(f"{cls.__name__}: expected the fields {want}, got {got}")
    obj = object.__new__(cls)
    obj.__dict__.update(values)
    return obj


@dataclass(frozen=True)
class Observation:
    """What the controller may see in one control period: nothing else.

    See docs/METHOD.md §The problem.

    Attributes:
        features_px: image features x(k), shape (m,) [px].
        target_px: desired features x_d(k), shape (m,) [px].
        theta_deg: angles of the controlled joints, shape (n,) [deg].
        tau_Nm: torques of the controlled joints over the last period, shape (n,) [N·m].
        period_s: control period T [s].
        next_target_px: desired features one period ahead, x_d(k+1), shape (m,) [px], or
            ``None`` when the caller does not know them. Only the feed-forward option uses
            it. It is not privileged information: the controller's own reference schedule
            gives it, as it gives x_d(k).
    """

    features_px: FloatArray
    target_px: FloatArray
    theta_deg: FloatArray
    tau_Nm: FloatArray
    period_s: float
    next_target_px: FloatArray | None = None


@dataclass(frozen=True)
class StepRecord:
    """Everything a control method computed in one step (all arrays read-only).

    Attributes:
        k: sample index.
        x_px: features x(k), shape (m,) [px].
        xd_px: targets x_d(k), shape (m,) [px].
        e_px: error e(k) = x − x_d, shape (m,) [px].
        jhat: the Jacobian the step used, shape (m, n) [px/deg]: the estimate Ĵ(k), or
            the true image Jacobian for an oracle method.
        phi1: Φ1(k), shape (n, n) [-]; ``None`` for a method without the paper's potentials.
        phi2: Φ2(k), shape (n, n) [1/deg²]; ``None`` likewise.
        phi3: Φ3(k), shape (n, n) [-]; ``None`` likewise.
        phi: the weight Φ(k) of the least-norm solution ``J#``, shape (n, n): Σ α_i Φ_i + εI
            for the paper's method, I for a plain pseudo-inverse, Chan–Dubey's W for WLN.
        j_pinv: J#(jhat, Φ), shape (n, m) [deg/px].
        u_deg: commanded joint displacement u(k), shape (n,) [deg].
        limit_scale: factor applied by strict-limit mode (1.0 when off or unused).
        clamped: indices of the joints strict-limit mode held at a limit this step.
        method: registry name of the method that made the step.
        oracle: True when the step used the true Jacobian (not available to a real
            uncalibrated controller).
        u_ff_deg: the feed-forward part ``J#·(x_d(k+1) − x_d(k))`` of u, shape (n,) [deg];
            ``None`` when feed-forward is off.
        u_null_deg: the null-space part of u (gradient projection), shape (n,) [deg];
            ``None`` for a method without one.
    """

    k: int
    x_px: FloatArray
    xd_px: FloatArray
    e_px: FloatArray
    jhat: FloatArray
    phi1: FloatArray | None
    phi2: FloatArray | None
    phi3: FloatArray | None
    phi: FloatArray
    j_pinv: FloatArray
    u_deg: FloatArray
    limit_scale: float
    clamped: tuple[int, ...] = ()
    method: str = "adaptive_wpinv"
    oracle: bool = False
    u_ff_deg: FloatArray | None = None
    u_null_deg: FloatArray | None = None


class CheckedObservation(NamedTuple):
    """An :class:`Observation` validated for m features and n joints (float64 copies).

    Attributes:
        x: x(k), shape (m,) [px].
        xd: x_d(k), shape (m,) [px].
        theta: θ(k), shape (n,) [deg].
        tau: τ(k), shape (n,) [N·m].
        period: T > 0 [s].
        xd_next: x_d(k+1), shape (m,) [px], or ``None`` when not requested.
    """

    x: FloatArray
    xd: FloatArray
    theta: FloatArray
    tau: FloatArray
    period: float
    xd_next: FloatArray | None


def check_observation(
    obs: Observation, m: int, n: int, *, need_next_target: bool = False
) -> CheckedObservation:
    """Validate ``obs`` for m features and n joints.

    Raises:
        ShapeError, NonFiniteError: an array has the wrong shape or a NaN (named).
        InvalidParameterError: ``period_s`` is not > 0.
        MissingInputError: ``need_next_target`` and ``obs.next_target_px`` is ``None``.
    """
    quick = _checked_at_once(obs, m, n, need_next_target)
    if quick is not None:
        return quick
    x = as_vector(obs.features_px, "features_px", m)
    xd = as_vector(obs.target_px, "target_px", m)
    theta = as_vector(obs.theta_deg, "theta_deg", n)
    tau = as_vector(obs.tau_Nm, "tau_Nm", n)
    period = positive_scalar(obs.period_s, "period_s")
    xd_next: FloatArray | None = None
    if need_next_target:
        if obs.next_target_px is None:
            raise MissingInputError(
                "next_target_px: feed-forward needs x_d(k+1), the target one period ahead"
            )
        xd_next = as_vector(obs.next_target_px, "next_target_px", m)
    return CheckedObservation(x, xd, theta, tau, period, xd_next)


def _checked_at_once(
    obs: Observation, m: int, n: int, need_next_target: bool
) -> CheckedObservation | None:
    """:func:`check_observation` of float64 arrays of the right shapes, all finite: one
    copy and one finiteness test for all of them (the arrays are views of that copy).

    None when anything is off: the caller then checks field by field and names it.
    """
    parts = [obs.features_px, obs.target_px, obs.theta_deg, obs.tau_Nm]
    sizes = [m, m, n, n]
    if need_next_target:
        parts.append(obs.next_target_px)  # type: ignore[arg-type]
        sizes.append(m)
    for part, size in zip(parts, sizes, strict=True):
        if type(part) is not np.ndarray or part.dtype != np.float64 or part.shape != (size,):
            return None
    buf = np.concatenate(parts)
    if not np.isfinite(buf).all():
        return None
    period = positive_scalar(obs.period_s, "period_s")
    a, b, c = m, 2 * m, 2 * m + n
    xd_next = buf[c + n :] if need_next_target else None
    return CheckedObservation(buf[:a], buf[a:b], buf[b:c], buf[c : c + n], period, xd_next)
