"""Names of the sample columns (one row per control cycle), shared by CSV, DB and API."""

from __future__ import annotations

from server.sim.config import RunConfig


def sample_columns(config: RunConfig) -> list[str]:
    """Column names for a run, in order.

    ``k``, ``t_s``; per feature i (1-based) ``x_{i}_px``, ``xd_{i}_px``, ``e_{i}_px``;
    per joint j = 1..7 ``theta_{j}_deg``, ``tau_{j}_Nm``; per active joint
    ``u_{j}_deg``; ``Jhat_{i}_{j}`` and ``Jtrue_{i}_{j}`` [px/deg] for active j;
    ``Phi_{a}_{b}`` for active a, b; ``track_score``, ``track_err_px``.
    """
    feats = range(1, len(config.features) + 1)
    act = config.active_joints
    cols = ["k", "t_s"]
    for i in feats:
        cols += [f"x_{i}_px", f"xd_{i}_px", f"e_{i}_px"]
    for j in range(1, 8):
        cols += [f"theta_{j}_deg", f"tau_{j}_Nm"]
    cols += [f"u_{j}_deg" for j in act]
    cols += [f"Jhat_{i}_{j}" for i in feats for j in act]
    cols += [f"Jtrue_{i}_{j}" for i in feats for j in act]
    cols += [f"Phi_{a}_{b}" for a in act for b in act]
    cols += ["track_score", "track_err_px"]
    return cols
