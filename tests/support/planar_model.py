"""A small planar model of the paper's experiment, written for the core tests.

Shoulder pitch (joint 2) and wrist pitch (joint 6) of a 3R planar arm with the
elbow held, a pinhole hand camera looking along the tool axis, a fixed target
point ahead, and a static gravity-torque model. Angles in degrees, features in
pixels, torques in N·m: the units of docs/METHOD.md §Units. Kinematic plant: θ += u.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from core import (
    JacobianEstimator,
    Method,
    MethodSettings,
    Observation,
    ServoController,
    StepRecord,
    make_method,
)

G = 9.81


@dataclass
class PlanarArm:
    """Planar shoulder–elbow–wrist arm with a hand camera (x forward, z up)."""

    l_upper_m: float = 0.450
    l_fore_m: float = 0.480
    l_hand_m: float = 0.070
    elbow_deg: float = 10.0
    f_px: float = 290.0
    cy_px: float = 120.0
    target_m: tuple[float, float] = (1.25, 0.0)
    masses_kg: tuple[float, float, float] = (8.4, 7.8, 1.7)
    theta_deg: np.ndarray = field(default_factory=lambda: np.array([30.0, 50.0]))

    def _points(self, q2: float, q6: float) -> tuple[np.ndarray, ...]:
        a1 = np.radians(q2)
        a2 = a1 + np.radians(self.elbow_deg)
        a3 = a2 + np.radians(q6)
        elbow = self.l_upper_m * np.array([np.sin(a1), np.cos(a1)])
        wrist = elbow + self.l_fore_m * np.array([np.sin(a2), np.cos(a2)])
        cam = wrist + self.l_hand_m * np.array([np.sin(a3), np.cos(a3)])
        return elbow, wrist, cam, np.array([a3])

    def feature_px(self, theta_deg: np.ndarray | None = None) -> float:
        """Vertical image coordinate v of the target [px], downward positive."""
        q2, q6 = self.theta_deg if theta_deg is None else theta_deg
        _, _, cam, (beta,) = self._points(q2, q6)
        d = np.array([np.sin(beta), np.cos(beta)])
        up = np.array([-np.cos(beta), np.sin(beta)])
        r = np.array(self.target_m) + np.array([0.0, self._target_height()]) - cam
        return float(self.cy_px - self.f_px * (r @ up) / (r @ d))

    def _target_height(self) -> float:
        return 0.0

    def true_jacobian(self) -> np.ndarray:
        """Finite-difference ∂v/∂θ, shape (1, 2) [px/deg]."""
        h = 1e-4
        J = np.zeros((1, 2))
        for j in range(2):
            dq = np.zeros(2)
            dq[j] = h
            J[0, j] = (
                self.feature_px(self.theta_deg + dq) - self.feature_px(self.theta_deg - dq)
            ) / (2 * h)
        return J

    def torque_Nm(self) -> np.ndarray:
        """Static gravity torque at the shoulder and the wrist, shape (2,) [N·m]."""
        q2, q6 = self.theta_deg
        elbow, wrist, cam, _ = self._points(q2, q6)
        m1, m2, m3 = self.masses_kg
        tau2 = G * (m1 * elbow[0] / 2 + m2 * (elbow[0] + wrist[0]) / 2 + m3 * cam[0])
        tau6 = G * m3 * (cam[0] - wrist[0]) / 2
        return np.array([tau2, tau6])


def aim_target_at_camera(arm: PlanarArm) -> None:
    """Place the target on the optical axis at the current pose (feature = cy)."""
    q2, q6 = arm.theta_deg
    _, _, cam, (beta,) = arm._points(q2, q6)
    d = np.array([np.sin(beta), np.cos(beta)])
    arm.target_m = tuple(cam + 0.8 * d)  # type: ignore[assignment]


@dataclass
class ClosedLoopResult:
    theta_deg: np.ndarray  # (N+1, 2)
    u_deg: np.ndarray  # (N, 2)
    e_px: np.ndarray  # (N,)
    jhat: np.ndarray  # (N, 2)

    def share(self) -> np.ndarray:
        """Each joint's share of total |Δθ|, shape (2,)."""
        total = np.abs(self.u_deg).sum(axis=0)
        return total / total.sum()


def planar_observation(
    x: float = 110.0,
    xd: float = 100.0,
    theta: tuple[float, float] = (30.0, 50.0),
    **fields: Any,
) -> Observation:
    """One observation of the 1 × 2 case: feature ``x`` against ``xd`` [px], θ = (S2, W1)
    [deg], torques (40, 0.5) [N·m], T = 34 ms; ``fields``: other Observation fields."""
    return Observation(
        features_px=np.array([x]),
        target_px=np.array([xd]),
        theta_deg=np.array(theta),
        tau_Nm=np.array([40.0, 0.5]),
        period_s=0.034,
        **fields,
    )


def run_case(
    alpha: tuple[float, float, float],
    J0: tuple[float, float] = (-10.0, -1.0),
    *,
    steps: int = 1500,
    schedule: tuple[float, ...] = (-60.0, 60.0, -60.0),
    period_s: float = 0.034,
    strict_limits: bool = False,
) -> ClosedLoopResult:
    """Run the paper's loop on the planar model with a step target schedule [px]."""
    arm = PlanarArm()
    aim_target_at_camera(arm)
    est = JacobianEstimator(np.array([J0]), rho=0.5)
    ctl = ServoController(
        est,
        gain=0.05,
        alpha=alpha,
        joint_ranges_deg=[None, (47.0, 53.0)],
        strict_limits=strict_limits,
    )
    return _close_loop(
        arm, ctl.step, step_offsets(schedule, steps), steps, period_s, next_target=False
    )


def step_offsets(schedule: tuple[float, ...], steps: int) -> Callable[[int], float]:
    """Target offset [px] at sample k: ``schedule`` in equal segments over ``steps``."""
    seg = steps // len(schedule)
    return lambda k: schedule[min(k // seg, len(schedule) - 1)]


def sine_offsets(amplitude_px: float, period_samples: float) -> Callable[[int], float]:
    """Target offset [px] at sample k: ``A sin(2π k / period)``."""
    return lambda k: amplitude_px * float(np.sin(2.0 * np.pi * k / period_samples))


def planar_method(
    name: str,
    J0: tuple[float, float] = (-10.0, -1.0),
    *,
    w1_range_deg: tuple[float, float] = (47.0, 53.0),
    **settings: Any,
) -> Method:
    """The method ``name`` for the planar model: S2 free, W1 in ``w1_range_deg``.

    The paper's method gets CASE 3's α = (0, 2e-5, 1) unless ``alpha`` is given.
    """
    settings.setdefault("alpha", (0.0, 2.0e-5, 1.0))
    return make_method(
        name,
        MethodSettings(
            J0=np.array([J0]),
            gain=settings.pop("gain", 0.05),
            joint_ranges_deg=[None, w1_range_deg],
            **settings,
        ),
    )


def run_method(
    method: Method,
    *,
    steps: int = 1500,
    offsets: Callable[[int], float] | None = None,
    period_s: float = 0.034,
    arm: PlanarArm | None = None,
) -> ClosedLoopResult:
    """Close the loop of any :class:`~core.methods.Method` on the planar model.

    The target is ``x(0) + offsets(k)`` [px] (default: the step schedule of
    :func:`run_case`); every observation carries x_d(k+1), and an oracle is handed the
    model's true Jacobian (finite differences of the projection).
    """
    arm = PlanarArm() if arm is None else arm
    aim_target_at_camera(arm)
    offsets = step_offsets((-60.0, 60.0, -60.0), steps) if offsets is None else offsets

    def step(obs: Observation) -> StepRecord:
        return method.step(obs, true_jacobian=arm.true_jacobian() if method.oracle else None)

    return _close_loop(arm, step, offsets, steps, period_s, next_target=True)


def _close_loop(
    arm: PlanarArm,
    step: Callable[[Observation], StepRecord],
    offsets: Callable[[int], float],
    steps: int,
    period_s: float,
    *,
    next_target: bool,
) -> ClosedLoopResult:
    """``steps`` samples of the kinematic loop θ += u on ``arm``, target x(0) + offsets(k)
    [px]; with ``next_target`` every observation carries x_d(k+1)."""
    x0 = arm.feature_px()
    thetas, us, es, js = [arm.theta_deg.copy()], [], [], []
    for k in range(steps):
        obs = Observation(
            features_px=np.array([arm.feature_px()]),
            target_px=np.array([x0 + offsets(k)]),
            theta_deg=arm.theta_deg.copy(),
            tau_Nm=arm.torque_Nm(),
            period_s=period_s,
            next_target_px=np.array([x0 + offsets(k + 1)]) if next_target else None,
        )
        rec = step(obs)
        arm.theta_deg = arm.theta_deg + rec.u_deg
        thetas.append(arm.theta_deg.copy())
        us.append(rec.u_deg.copy())
        es.append(rec.e_px[0])
        js.append(rec.jhat[0].copy())
    return ClosedLoopResult(np.array(thetas), np.array(us), np.array(es), np.array(js))


def staircase_offsets(
    step_px: float = 10.0, amplitude_px: float = 60.0, dwell: int = 30
) -> tuple[Callable[[int], float], int]:
    """The paper's staircase 0 → −A → +A → 0 in ``step_px`` steps, ``dwell`` samples each.

    Returns the offset function [px] and the number of samples (the last level is held
    for six dwells).
    """
    n = round(amplitude_px / step_px)
    levels = (
        [-step_px * i for i in range(1, n + 1)]
        + [-amplitude_px + step_px * i for i in range(1, 2 * n + 1)]
        + [amplitude_px - step_px * i for i in range(1, n + 1)]
    )

    def offset(k: int) -> float:
        i = k // dwell - 1
        return 0.0 if i < 0 else float(levels[min(i, len(levels) - 1)])

    return offset, dwell * (len(levels) + 6)
