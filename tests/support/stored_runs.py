"""Runs written straight into a RunStore with known joint angles (for replay tests)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from server.sim.columns import sample_columns
from server.sim.config import RunConfig, preset
from server.store import RunStore

HOME_DEG = np.array([0.0, 30.0, 0.0, 10.0, 0.0, 50.0, 0.0])
"""The PA10's home posture [deg]."""


def swing_deg(t_s: np.ndarray, scale: float = 1.0) -> np.ndarray:
    """The stored angles of the synthetic run, shape (N, 7) [deg]: S2 and W1 swing, the rest
    stay at home (S2 +10° and W1 −8° at t = 1 s, back at t = 2 s, …; times ``scale``)."""
    out = np.tile(HOME_DEG, (len(t_s), 1))
    out[:, 1] += scale * 10.0 * np.sin(np.pi * t_s / 2.0)
    out[:, 5] -= scale * 8.0 * np.sin(np.pi * t_s / 2.0)
    return out


def store_run(
    store: RunStore,
    config: RunConfig | None = None,
    *,
    status: str = "finished",
    events: Sequence[tuple[float, str, dict[str, Any]]] = (),
    preset_name: str | None = "case3",
    scale: float = 1.0,
    peaks: dict[tuple[int, str], float] | None = None,
) -> str:
    """A run with ``swing_deg(t, scale)`` angles, e = x − xd = 2 sin t px and the events;
    ``peaks``: (cycle k, column) → a value that one cycle has instead."""
    cfg = config if config is not None else preset("case3", {"duration_s": 4.0})
    columns = sample_columns(cfg)
    n = cfg.n_cycles
    t = np.arange(n) * cfg.control_period_s
    rows = np.zeros((n, len(columns)))
    col = {c: i for i, c in enumerate(columns)}
    rows[:, col["k"]] = np.arange(n)
    rows[:, col["t_s"]] = t
    theta = swing_deg(t, scale)
    for j in range(1, 8):
        rows[:, col[f"theta_{j}_deg"]] = theta[:, j - 1]
        rows[:, col[f"tau_{j}_Nm"]] = 0.1 * j
    for i in range(1, len(cfg.features) + 1):
        rows[:, col[f"xd_{i}_px"]] = 120.0
        rows[:, col[f"x_{i}_px"]] = 120.0 + 2.0 * np.sin(t)
        rows[:, col[f"e_{i}_px"]] = 2.0 * np.sin(t)
    for name in columns:
        if name.startswith("Jhat_") or name.startswith("Jtrue_"):
            rows[:, col[name]] = -5.0
        if name.startswith("Phi_") and name.split("_")[1] == name.split("_")[2]:
            rows[:, col[name]] = 1.0 + t
    rows[:, col["track_score"]] = 1.0
    for (k, name), value in (peaks or {}).items():
        rows[k, col[name]] = value
    run_id = store.create_run(cfg.model_dump(mode="json"), preset=preset_name, status="running")
    store.set_columns(run_id, columns)
    store.append_samples(run_id, 0, rows)
    for t_s, kind, payload in events:
        store.append_event(run_id, t_s, kind, payload)
    store.finish_run(run_id, status, reason=None)
    return run_id
