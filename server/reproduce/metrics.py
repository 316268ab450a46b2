"""The numbers of one run that the claims are judged on, built on the run's summary.

The summary (:class:`server.sim.summary.RunSummary`) already holds each joint's motion
Σ|u| and its share (None when nothing moved), the final error and how each ranged joint
used its range; this module adds what only the reproduction needs (Ĵ against the true
J, time within the range, who moved in which regime). The true Jacobian columns are
simulator ground truth, used here for diagnostics only (the controller never sees them).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from server.sim.columns import SampleTable
from server.sim.config import JOINT_NAMES, RunConfig, StepsTarget
from server.sim.summary import RunSummary, motion_shares, range_use

MIDDLE_HALF_WIDTH = 0.25
"""The middle of a range is its central half: |θ − θmid| ≤ 0.25 · (θmax − θmin) [-]."""

NEAR_LIMIT_DEG = 0.5
"""A joint is near a limit within this distance of it, or beyond it [deg]."""

BANDS_DEG: tuple[float, ...] = (0.0, 0.5, 1.0)
"""Widening of the range for the "time within the range ± b" fractions [deg]."""


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    """Angle between two vectors [deg] (NaN if either is zero or not finite)."""
    na, nb = float(np.linalg.norm(a)), float(np.linalg.norm(b))
    if not (na > 0 and nb > 0 and math.isfinite(na) and math.isfinite(nb)):
        return math.nan
    c = float(np.clip(np.dot(a, b) / (na * nb), -1.0, 1.0))
    return math.degrees(math.acos(c))


def final_leg_start_s(config: RunConfig) -> float:
    """Start of the schedule's final leg [s]: the last target change that reverses direction.

    For a staircase 0 → −A → +A → 0 that is the first step down from +A. Schedules that
    are not steps (or never reverse) use the second half of the run.
    """
    sched = config.target.schedule
    if isinstance(sched, StepsTarget):
        levels = [0.0] + [s.offset_px[0] for s in sched.steps]
        times = [0.0] + [s.t_s for s in sched.steps]
        deltas = np.diff(levels)
        start = None
        for i in range(1, len(deltas)):
            if deltas[i] * deltas[i - 1] < 0:
                start = times[i + 1]
        if start is not None:
            return float(start)
    return 0.5 * config.duration_s


def jacobian_metrics(config: RunConfig, s: SampleTable) -> dict[str, Any]:
    """Ĵ against the true J (first feature row) [px/deg].

    Keys: ``J0``, ``jtrue_initial``, ``jhat_final``, ``jtrue_final``, ``angle_jhat_J0_deg``
    (direction change of Ĵ over the run), ``angle_jhat_jtrue_deg`` (final Ĵ vs final J),
    ``prediction_window_s`` and ``prediction_error`` = ‖(Ĵ(k) − J(k))·u(k)‖ / ‖J(k)·u(k)‖
    over the samples of the schedule's final leg (:func:`final_leg_start_s`, i.e. after
    the estimator has seen most of the run) [-]: how much of the image motion of its own
    commands the current Ĵ gets wrong (eq. 4).
    """
    act = config.active_joints
    jhat = np.column_stack([s.jhat(1, j) for j in act])
    jtrue = np.column_stack([s.jtrue(1, j) for j in act])
    u = np.column_stack([s.u_deg(j) for j in act])
    ok = np.all(np.isfinite(jhat), axis=1) & np.all(np.isfinite(jtrue), axis=1)
    ok &= np.all(np.isfinite(u), axis=1)
    J0 = np.array(config.J0[0] if config.J0 else [np.nan] * len(act), dtype=float)
    if not np.any(ok):
        return {"J0": J0.tolist(), "jhat_final": None, "jtrue_final": None}
    first, last = np.nonzero(ok)[0][[0, -1]]
    jf, jt = jhat[last], jtrue[last]
    t0 = final_leg_start_s(config)
    win = ok & (s["t_s"] >= t0 - 1e-9)
    true_motion = np.sum(jtrue[win] * u[win], axis=1)
    wrong = np.sum((jhat[win] - jtrue[win]) * u[win], axis=1)
    denom = float(np.linalg.norm(true_motion))
    return {
        "J0": J0.tolist(),
        "jtrue_initial": jtrue[first].tolist(),
        "jhat_final": jf.tolist(),
        "jtrue_final": jt.tolist(),
        "angle_jhat_J0_deg": _angle_deg(jf, J0),
        "angle_jhat_jtrue_deg": _angle_deg(jf, jt),
        "prediction_window_s": [t0, float(s["t_s"][last])],
        "prediction_error": float(np.linalg.norm(wrong)) / denom if denom > 0 else None,
    }


def range_metrics(
    config: RunConfig, s: SampleTable, joint: str, lo: float, hi: float, summary: RunSummary
) -> dict[str, Any]:
    """How one ranged joint [deg] used its range (lo, hi), and who moved in which regime.

    ``range_deg``, ``min_reached_deg``, ``max_reached_deg`` and ``max_excursion_deg`` are the
    summary's (``summary.joint_ranges``); added here: ``span_deg``, ``time_within`` and the
    regimes, by the ranged joint's angle θ(k) [deg] at each sample:

    - ``middle``: |θ − θmid| ≤ :data:`MIDDLE_HALF_WIDTH` · (hi − lo);
    - ``near_limit_toward``: within :data:`NEAR_LIMIT_DEG` of a limit (or beyond) while
      the image error asks this joint to move further toward that limit, i.e.
      sign(θ − θmid) = sign(−e / J_true) (J_true: ground-truth column of this joint);
    - ``near_limit_away``: near a limit while the error asks it to move away.

    Each regime reports ``n_samples``, ``motion_deg`` (Σ|u| per active joint) and
    ``share`` (of the regime's total; None when nothing moved in it).
    """
    num = JOINT_NAMES.index(joint) + 1
    theta = s.theta_deg(num)
    use = summary.joint_ranges.get(joint) or range_use(theta, lo, hi)
    mid, width = 0.5 * (lo + hi), hi - lo
    excursion = np.maximum(lo - theta, theta - hi)
    out: dict[str, Any] = {
        "joint": joint,
        "range_deg": list(use.range_deg),
        "min_reached_deg": use.min_reached_deg,
        "max_reached_deg": use.max_reached_deg,
        "span_deg": use.max_reached_deg - use.min_reached_deg,
        "max_excursion_deg": use.max_excursion_deg,
        "time_within": {f"{b:g}": float(np.mean(excursion <= b)) for b in BANDS_DEG},
    }
    e = s["e_1_px"]
    jcol = s.jtrue(1, num)
    wanted = -np.sign(e) * np.sign(jcol)  # direction of this joint that reduces |e|
    dist = np.minimum(theta - lo, hi - theta)
    near = dist <= NEAR_LIMIT_DEG
    toward = near & (np.sign(theta - mid) * wanted > 0)
    away = near & (np.sign(theta - mid) * wanted < 0)
    middle = np.abs(theta - mid) <= MIDDLE_HALF_WIDTH * width
    u = {
        name: np.abs(s.u_deg(j))
        for j, name in zip(config.active_joints, config.active_joint_names, strict=True)
    }
    regimes = {}
    for name, mask in (
        ("middle", middle),
        ("near_limit_toward", toward),
        ("near_limit_away", away),
    ):
        motion = {k: float(np.nansum(v[mask])) for k, v in u.items()}
        regimes[name] = {
            "n_samples": int(mask.sum()),
            "motion_deg": motion,
            "share": motion_shares(motion),
        }
    out["regimes"] = regimes
    return out


def run_metrics(config: RunConfig, summary: RunSummary, s: SampleTable) -> dict[str, Any]:
    """All numbers of one run.

    Keys: ``n_samples``, ``motion_deg`` and ``share`` per active joint (the summary's
    ``total_motion_deg`` [deg] and ``motion_share`` [-], None when nothing moved),
    ``final_error_px`` (the summary's [px]), ``phi_diag_final`` (Φ's diagonal at the last
    sample [-]), ``jacobian`` (:func:`jacobian_metrics`), ``ranges`` per ranged joint
    (:func:`range_metrics`).
    """
    out: dict[str, Any] = {"n_samples": summary.n_samples}
    if s.n == 0:
        return out
    out["motion_deg"] = dict(summary.total_motion_deg)
    out["share"] = dict(summary.motion_share)
    out["final_error_px"] = summary.final_error_px
    out["phi_diag_final"] = {
        name: float(s.phi(j, j)[-1])
        for j, name in zip(config.active_joints, config.active_joint_names, strict=True)
    }
    out["jacobian"] = jacobian_metrics(config, s)
    out["ranges"] = {
        name: range_metrics(config, s, name, lo, hi, summary)
        for name, (lo, hi) in config.joint_ranges_deg.items()
    }
    return out
