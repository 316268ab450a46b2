"""The summary of a run, computed from its sample rows (the same for CLI, API and report)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from server.sim.config import JOINT_NAMES, RunConfig


def _col(columns: list[str], rows: np.ndarray, name: str) -> np.ndarray:
    return rows[:, columns.index(name)]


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


def summarize(config: RunConfig, columns: list[str], rows: np.ndarray) -> dict[str, Any]:
    """Summary numbers of a run; every key names its unit.

    Keys: ``n_samples``, ``sim_time_s``, ``final_error_px``, ``settle_time_s`` (after the
    last target change; None if not settled), ``motion_share`` and ``total_motion_deg``
    per active joint (share of the commanded Σ|u|), ``measured_motion_share`` and
    ``measured_motion_deg`` (the same from the measured Σ|Δθ|), ``joint_ranges`` per ranged
    joint (min/max reached [deg], samples outside, largest excursion [deg]),
    ``peak_abs_tau_Nm`` per joint, ``rms_track_err_px`` (tracked vs projected point).
    """
    out: dict[str, Any] = {"n_samples": int(rows.shape[0])}
    if rows.shape[0] == 0:
        return out
    m = len(config.features)
    t = _col(columns, rows, "t_s")
    out["sim_time_s"] = float(t[-1] + config.control_period_s)
    e = np.column_stack([_col(columns, rows, f"e_{i}_px") for i in range(1, m + 1)])
    err = np.abs(e).max(axis=1)
    out["final_error_px"] = float(err[-1])
    out["settle_time_s"] = settle_time_s(
        t, err, config.target.change_times_s()[-1], config.settle_tolerance_px
    )
    moves = {}
    for j, name in zip(config.active_joints, config.active_joint_names, strict=True):
        u = _col(columns, rows, f"u_{j}_deg")
        moves[name] = float(np.nansum(np.abs(u)))
    total = sum(moves.values())
    out["total_motion_deg"] = moves
    out["motion_share"] = {k: (v / total if total > 0 else 0.0) for k, v in moves.items()}
    measured = {}
    for j, name in zip(config.active_joints, config.active_joint_names, strict=True):
        theta = _col(columns, rows, f"theta_{j}_deg")
        measured[name] = float(np.abs(np.diff(theta)).sum())
    total_measured = sum(measured.values())
    out["measured_motion_deg"] = measured
    out["measured_motion_share"] = {
        k: (v / total_measured if total_measured > 0 else 0.0) for k, v in measured.items()
    }
    ranges = {}
    for name, (lo, hi) in config.joint_ranges_deg.items():
        theta = _col(columns, rows, f"theta_{JOINT_NAMES.index(name) + 1}_deg")
        excursion = np.maximum(lo - theta, theta - hi)
        ranges[name] = {
            "range_deg": [lo, hi],
            "min_reached_deg": float(theta.min()),
            "max_reached_deg": float(theta.max()),
            "samples_outside": int(np.sum(excursion > 0)),
            "max_excursion_deg": float(max(0.0, excursion.max())),
        }
    out["joint_ranges"] = ranges
    out["peak_abs_tau_Nm"] = {
        name: float(np.abs(_col(columns, rows, f"tau_{j + 1}_Nm")).max())
        for j, name in enumerate(JOINT_NAMES)
    }
    track = _col(columns, rows, "track_err_px")
    track = track[np.isfinite(track)]
    out["rms_track_err_px"] = float(np.sqrt(np.mean(track**2))) if track.size else None
    return out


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
