"""The summary of a run, computed from its sample rows (the same for CLI, API and report).

:class:`RunSummary` is the one typed form: every field names its unit in its description
(the API's OpenAPI schema shows them), per-joint values are keyed by joint name (the run's
active joints, or all 7 where that is said), per-feature values by feature name.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from core import method_class
from server.sim.columns import FEATURE_STATUS_CODES, SampleTable
from server.sim.config import JOINT_NAMES, RunConfig

__all__ = [
    "JointRangeUse",
    "RunSummary",
    "motion_shares",
    "range_use",
    "settle_time_s",
    "summarize",
    "wall_timing",
]

_PER_ACTIVE = "per active joint, keyed by joint name"


class JointRangeUse(BaseModel):
    """How one joint used its Φ2 range over a run."""

    model_config = ConfigDict(extra="ignore")

    range_deg: tuple[float, float] = Field(description="The range (low, high) [deg]")
    min_reached_deg: float = Field(description="Smallest angle reached [deg]")
    max_reached_deg: float = Field(description="Largest angle reached [deg]")
    samples_outside: int = Field(description="Samples with the angle outside the range [-]")
    max_excursion_deg: float = Field(
        description="Largest distance beyond the range, 0 if it never left it [deg]"
    )


class RunSummary(BaseModel):
    """Summary numbers of a run; each field's description gives its unit.

    A run with no samples has ``n_samples = 0`` and None / empty values elsewhere.
    ``motion_share`` of a joint is None when no joint moved (the share is undefined).
    """

    model_config = ConfigDict(extra="ignore")

    method: str = Field(
        default="adaptive_wpinv",
        description="The control method that ran (docs/METHOD.md §Baselines)",
    )
    oracle: bool = Field(
        default=False,
        description="True when that method was handed the true image Jacobian (an oracle, "
        "not available to an uncalibrated controller)",
    )
    feedforward: bool = Field(
        default=False, description="True when the command included the feed-forward term"
    )
    n_samples: int = Field(default=0, description="Sample rows, one per control cycle [-]")
    features: list[str] = Field(
        default_factory=list, description="The run's features in order, 'u' | 'v' (m of them)"
    )
    joints: list[str] = Field(
        default_factory=list, description="The run's active joints in order (n of them)"
    )
    sim_time_s: float | None = Field(default=None, description="Simulated time covered [s]")
    final_error_px: float | None = Field(
        default=None, description="Largest |e| over the features at the last sample [px]"
    )
    final_abs_error_px: dict[str, float] = Field(
        default_factory=dict,
        description="|e| at the last sample per feature, keyed by its name [px]",
    )
    settle_time_s: float | None = Field(
        default=None,
        description="Time after the last target change from which every |e| stays below "
        "settle_tolerance_px [s]; None if it never settles",
    )
    total_motion_deg: dict[str, float] = Field(
        default_factory=dict, description=f"Commanded motion Σ|u| {_PER_ACTIVE} [deg]"
    )
    motion_share: dict[str, float | None] = Field(
        default_factory=dict,
        description=f"Share of the commanded motion Σ|u| {_PER_ACTIVE} [-]; None when "
        "nothing moved",
    )
    measured_motion_deg: dict[str, float] = Field(
        default_factory=dict, description=f"Measured motion Σ|Δθ| {_PER_ACTIVE} [deg]"
    )
    measured_motion_share: dict[str, float | None] = Field(
        default_factory=dict,
        description=f"Share of the measured motion Σ|Δθ| {_PER_ACTIVE} [-]; None when "
        "nothing moved",
    )
    joint_ranges: dict[str, JointRangeUse] = Field(
        default_factory=dict, description="Use of each Φ2 range, keyed by joint name [deg]"
    )
    peak_abs_tau_Nm: dict[str, float] = Field(
        default_factory=dict, description="Largest |τ| of each of the 7 joints, by name [N·m]"
    )
    rms_track_err_px: float | None = Field(
        default=None, description="RMS distance tracked vs projected point [px]"
    )
    wall_time_s: float | None = Field(
        default=None, description="Wall time of the run, set-up excluded [s]"
    )
    realtime_factor: float | None = Field(
        default=None, description="Simulated time / wall time [-]"
    )

    control_period_ms_mean: float | None = Field(
        default=None, description="Mean wall time between cycle starts, pauses excluded [ms]"
    )
    control_period_ms_p50: float | None = Field(
        default=None, description="Median wall time between cycle starts [ms]"
    )
    control_period_ms_p95: float | None = Field(
        default=None, description="95th percentile of the wall time between cycle starts [ms]"
    )
    control_period_ms_p99: float | None = Field(
        default=None, description="99th percentile of the wall time between cycle starts [ms]"
    )
    control_period_ms_max: float | None = Field(
        default=None, description="Longest wall time between cycle starts [ms]"
    )
    cycle_wall_ms_mean: float | None = Field(
        default=None, description="Mean wall time a cycle worked (start to its sleep) [ms]"
    )
    cycle_wall_ms_p50: float | None = Field(
        default=None, description="Median wall time a cycle worked [ms]"
    )
    cycle_wall_ms_p95: float | None = Field(
        default=None, description="95th percentile of the wall time a cycle worked [ms]"
    )
    cycle_wall_ms_p99: float | None = Field(
        default=None, description="99th percentile of the wall time a cycle worked [ms]"
    )
    cycle_wall_ms_max: float | None = Field(
        default=None, description="Longest wall time a cycle worked [ms]"
    )
    cycles_per_wall_s: float | None = Field(
        default=None, description="Control cycles computed per second of wall time [1/s]"
    )
    rms_tau_Nm: dict[str, float] = Field(
        default_factory=dict, description=f"RMS servo torque {_PER_ACTIVE} [N·m]"
    )
    dropped_cycles: int = Field(default=0, description="Cycles whose frame was dropped [-]")
    occluded_cycles: int = Field(
        default=0, description="Cycles with the marker occluded and not measured [-]"
    )
    lost_cycles: int = Field(
        default=0, description="Cycles with the tracker lost (no fault active) [-]"
    )
    explore_cycles: int = Field(
        default=0, description="Cycles of the exploratory motion that measured Ĵ(0) [-]"
    )
    J0_measured: list[list[float]] | None = Field(
        default=None,
        description="Ĵ(0) measured by the exploration, features × active joints [px/deg]; "
        "None when J0 was given",
    )


def settle_time_s(t: np.ndarray, err: np.ndarray, since_s: float, tol_px: float) -> float | None:
    """Time after ``since_s`` from which ``err`` (max |e| per row) stays below ``tol_px``.

    Returns None when the run never settles after ``since_s``.
    """
    after = t >= since_s - 1e-9
    if not np.any(after):
        return None
    e = err[after]
    bad = np.nonzero(~(e < tol_px))[0]
    if bad.size == 0:
        return 0.0
    last_bad = bad[-1]
    if last_bad == e.size - 1:
        return None
    return float(t[after][last_bad + 1] - since_s)


def motion_shares(motion_deg: Mapping[str, float]) -> dict[str, float | None]:
    """Each joint's share of the total motion [-]; None for all when nothing moved."""
    total = sum(motion_deg.values())
    return {k: (v / total if total > 0 else None) for k, v in motion_deg.items()}


def range_use(theta_deg: np.ndarray, lo: float, hi: float) -> JointRangeUse:
    """How a joint's angles [deg] (one per sample, at least one) used the range (lo, hi)."""
    excursion = np.maximum(lo - theta_deg, theta_deg - hi)
    return JointRangeUse(
        range_deg=(lo, hi),
        min_reached_deg=float(theta_deg.min()),
        max_reached_deg=float(theta_deg.max()),
        samples_outside=int(np.sum(excursion > 0)),
        max_excursion_deg=float(max(0.0, excursion.max())),
    )


def summarize(config: RunConfig, columns: Sequence[str], rows: np.ndarray) -> RunSummary:
    """The summary of a run's sample rows (no wall timing: :class:`ServoRun` adds it)."""
    s = SampleTable(columns, rows)
    features: list[str] = list(config.features)
    joints = list(config.active_joint_names)
    method, oracle, ff = config.method, method_class(config.method).oracle, config.feedforward
    if s.n == 0:
        return RunSummary(
            n_samples=0,
            features=features,
            joints=joints,
            method=method,
            oracle=oracle,
            feedforward=ff,
        )
    t = s["t_s"]
    e = np.abs(s.e_px())
    err = e.max(axis=1)
    active = list(zip(config.active_joints, config.active_joint_names, strict=True))
    moves = {name: float(np.nansum(np.abs(s.u_deg(j)))) for j, name in active}
    measured = {name: float(np.abs(np.diff(s.theta_deg(j))).sum()) for j, name in active}
    counts = _status_counts(s)
    return RunSummary(
        method=method,
        oracle=oracle,
        feedforward=ff,
        n_samples=s.n,
        features=features,
        joints=joints,
        # to the nanosecond: k · T in floats is 4.0120000000000005 s, not 4.012 s
        sim_time_s=round(float(t[-1] + config.control_period_s), 9),
        final_error_px=float(err[-1]),
        final_abs_error_px={f: float(v) for f, v in zip(config.features, e[-1], strict=True)},
        settle_time_s=settle_time_s(
            t, err, config.target.change_times_s()[-1], config.settle_tolerance_px
        ),
        total_motion_deg=moves,
        motion_share=motion_shares(moves),
        measured_motion_deg=measured,
        measured_motion_share=motion_shares(measured),
        joint_ranges={
            name: range_use(s.theta_deg(JOINT_NAMES.index(name) + 1), lo, hi)
            for name, (lo, hi) in config.joint_ranges_deg.items()
        },
        peak_abs_tau_Nm={
            name: float(np.abs(s.tau_Nm(j)).max()) for j, name in enumerate(JOINT_NAMES, 1)
        },
        rms_track_err_px=_rms(s["track_err_px"]),
        rms_tau_Nm={name: float(np.sqrt(np.mean(s.tau_Nm(j) ** 2))) for j, name in active},
        dropped_cycles=counts.get("dropped", 0),
        occluded_cycles=counts.get("occluded", 0),
        lost_cycles=counts.get("lost", 0),
    )


def _status_counts(s: SampleTable) -> dict[str, int]:
    """Cycles per ``feature_status`` (dropped, occluded, lost); 0 for older rows without it."""
    if "feature_status" not in s:
        return {}
    codes = s["feature_status"]
    return {
        name: int(np.sum(codes == FEATURE_STATUS_CODES[name]))
        for name in ("dropped", "occluded", "lost")
    }


def _rms(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(np.sqrt(np.mean(finite**2))) if finite.size else None


def wall_timing(
    periods_s: Sequence[float] | np.ndarray, busy_s: Sequence[float] | np.ndarray
) -> dict[str, float | None]:
    """Wall-clock timing of the control cycles, in milliseconds.

    Args:
        periods_s: wall time between the starts of successive cycles [s] (pauses excluded).
        busy_s: wall time each cycle worked, from its start to before its sleep [s].

    Returns:
        ``control_period_ms_mean/p50/p95/p99/max`` and ``cycle_wall_ms_mean/p50/p95/p99/max``
        (None when there is nothing to measure).
    """
    out: dict[str, float | None] = {}
    for name, values in (("control_period_ms", periods_s), ("cycle_wall_ms", busy_s)):
        ms = 1e3 * np.asarray(values, dtype=np.float64)
        out[f"{name}_mean"] = float(ms.mean()) if ms.size else None
        for q in (50, 95, 99):
            out[f"{name}_p{q}"] = float(np.percentile(ms, q)) if ms.size else None
        out[f"{name}_max"] = float(ms.max()) if ms.size else None
    return out
