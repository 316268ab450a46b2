"""A hand-made Snapshot for tests of what reads snapshots (plots, images)."""

from __future__ import annotations

import numpy as np

from server.sim.types import Snapshot


def snap(t_s: float = 0.0, **changes: object) -> Snapshot:
    base: dict[str, object] = dict(
        k=round(t_s / 0.034),
        t_s=t_s,
        features=("v",),
        theta_deg=np.array([0.0, 30.0, 0.0, 10.0, 0.0, 50.0, 0.0]),
        tau_Nm=np.arange(7, dtype=float),
        qpos=np.zeros(7),
        x_px=np.array([120.0]),
        xd_px=np.array([100.0]),
        e_px=np.array([20.0]),
        tracked_xy_px=np.array([160.0, 120.0]),
        truth_xy_px=np.array([160.0, 120.0]),
        jhat=np.array([[-10.0, -1.0]]),
        jtrue=np.array([[-11.0, -5.5]]),
        phi=np.array([[2.0, 0.1], [0.1, 3.0]]),
        u_deg=np.zeros(2),
        track_score=1.0,
        image=None,
        active_joints=(2, 6),
        joint_ranges_deg={"w1": (47.0, 53.0)},
        alpha=(0.0, 2e-5, 1.0),
        gain=0.05,
    )
    base.update(changes)
    return Snapshot(**base)  # type: ignore[arg-type]
