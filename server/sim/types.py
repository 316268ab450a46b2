"""The types a run shares with everything that drives or reads it.

``RunStatus`` (the life cycle, used by the store, the API, the manager, the view and the
dashboard), ``Snapshot`` (the latest cycle), ``Event`` (an applied change), ``Command``
(a change requested from another thread) and ``RunResult`` (how a run ended).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any, Literal

import numpy as np

if TYPE_CHECKING:
    from server.sim.summary import RunSummary


class RunStatus(enum.StrEnum):
    """Life cycle of a run: queued → running → finished | stopped | failed.

    ``interrupted``: the server stopped (crashed) while the run was queued or running.
    The values are the strings stored in SQLite and sent by the API.
    """

    QUEUED = "queued"
    RUNNING = "running"
    FINISHED = "finished"
    STOPPED = "stopped"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def terminal(self) -> bool:
        """True once the run has ended (it never changes again)."""
        return self in TERMINAL_STATUSES

    @property
    def active(self) -> bool:
        """True while the run is queued or running."""
        return self in ACTIVE_STATUSES


ACTIVE_STATUSES: frozenset[RunStatus] = frozenset({RunStatus.QUEUED, RunStatus.RUNNING})
"""A run in one of these may still change (stop it before deleting it)."""

TERMINAL_STATUSES: frozenset[RunStatus] = frozenset(RunStatus) - ACTIVE_STATUSES
"""A run in one of these has ended: finished, stopped, failed, interrupted."""

END_STATUSES: tuple[RunStatus, ...] = (RunStatus.FINISHED, RunStatus.STOPPED, RunStatus.FAILED)
"""How :meth:`ServoRun.execute` can end (``interrupted`` is set by the store, after a crash)."""


@dataclass(frozen=True, kw_only=True)
class Snapshot:
    """The latest cycle, published for the live view and the API (read-only arrays).

    Attributes:
        k: cycle index [-]; t_s: simulated time [s].
        features: the run's features in order, e.g. ``("v",)``, ``("u", "v")`` or
            ``("c0.u", "c0.v")`` (m of them).
        active_joints: the active joints, 1-based PA10 numbers (n of them).
        theta_deg: all 7 joint angles [deg]; tau_Nm: all 7 torques [N·m].
        qpos: MuJoCo qpos (for drawing the arm); x_px, xd_px, e_px: features (m,) [px].
        tracked_xy_px / truth_xy_px: measured and projected (u, v) of the first point [px].
        tracked_points_px / truth_points_px: the same for every tracked point (p, 2) [px],
        named by ``points`` (marker points: center, c0 … c3).
        jhat, jtrue: Ĵ and the true Jacobian, (m, n) [px/deg]; phi: Φ (n, n).
        u_deg: command (n,) [deg]; track_score: tracker score [-].
        image: latest hand image (H, W, 3) uint8, or None.
        joint_ranges_deg: the Φ2 ranges in force [deg]; alpha: (α1 [-], α2 [deg²], α3 [-]);
        gain: K [-] (all three as changed live).
        method: the control method that runs (docs/METHOD.md §Baselines; fixed for a run);
        oracle: True when that method is handed the true Jacobian.
    """

    k: int
    t_s: float
    features: tuple[str, ...]
    active_joints: tuple[int, ...]
    theta_deg: np.ndarray
    tau_Nm: np.ndarray
    qpos: np.ndarray
    x_px: np.ndarray
    xd_px: np.ndarray
    e_px: np.ndarray
    tracked_xy_px: np.ndarray
    truth_xy_px: np.ndarray
    jhat: np.ndarray
    jtrue: np.ndarray
    phi: np.ndarray
    u_deg: np.ndarray
    track_score: float
    image: np.ndarray | None
    joint_ranges_deg: dict[str, tuple[float, float]] = field(default_factory=dict)
    alpha: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gain: float = 0.0
    tracked_points_px: np.ndarray | None = None
    truth_points_px: np.ndarray | None = None
    points: tuple[str, ...] = ()
    method: str = "adaptive_wpinv"
    oracle: bool = False

    @property
    def feature_axes(self) -> list[int]:
        """Image axis of each feature: 0 for ``u`` (column), 1 for ``v`` (row).

        ``"u"``/``"v"`` are the marker centre's, ``"c0.u"`` a marker point's (see
        :func:`server.sim.config.parse_feature`).
        """
        return [0 if f.rpartition(".")[2] == "u" else 1 for f in self.features]


EventKind = Literal["set", "stop", "pause", "resume", "rejected"]
"""What an event records: an applied live change, a stop, a pause, a resume, a rejected
change (its payload names the error)."""


@dataclass(frozen=True)
class Event:
    """A change applied at a cycle boundary, at simulated time ``t_s`` [s]."""

    t_s: float
    kind: EventKind
    payload: dict[str, Any]

    def as_dict(self) -> dict[str, Any]:
        """``{"t_s", "kind", "payload"}`` (the form of the exported run document)."""
        return {"t_s": self.t_s, "kind": self.kind, "payload": dict(self.payload)}


@dataclass(frozen=True)
class Command:
    """A change requested from another thread, applied at the next cycle.

    kinds: ``set`` (payload: any of :data:`server.sim.live.LIVE_FIELDS`), ``stop``,
    ``pause``, ``resume``.
    """

    kind: Literal["set", "stop", "pause", "resume"]
    payload: dict[str, Any] = field(default_factory=dict)


@dataclass
class RunResult:
    """How a run ended (one of :data:`END_STATUSES`) and what it recorded."""

    status: RunStatus
    reason: str | None
    columns: list[str]
    rows: np.ndarray
    events: list[Event]
    summary: RunSummary


__all__ = [
    "ACTIVE_STATUSES",
    "END_STATUSES",
    "TERMINAL_STATUSES",
    "Command",
    "Event",
    "EventKind",
    "RunResult",
    "RunStatus",
    "Snapshot",
]
