"""A stored run, read back for replay: its samples as snapshots at any simulated time.

Everything comes from the run store (samples, events, config); nothing here touches a
live run. `StoredRun.snapshot` rebuilds the `Snapshot` of a stored cycle (no image: the
replay renders one from the stored posture), with α, K and the Φ2 ranges as the run's
events had set them by then.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field, replace
from typing import Any, Protocol

import mujoco
import numpy as np
from pydantic import ValidationError

from server.sim.columns import SampleTable
from server.sim.config import JOINT_NAMES, RunConfig, feature_points, parse_feature
from server.sim.types import TERMINAL_STATUSES, Snapshot

__all__ = [
    "MAX_REPLAY_ROWS",
    "EventMark",
    "ReplayStore",
    "StoredRun",
    "event_label",
    "load_stored_run",
    "qpos_of",
    "replayable_runs",
    "stored_run_of",
]

MAX_REPLAY_ROWS = 20_000
"""Most samples a replay holds (a longer run is read every k-th cycle) [-]."""


class ReplayStore(Protocol):
    """The run-store methods a replay reads (``server.store.RunStore``)."""

    def get_run(self, run_id: str) -> Any:
        """The run record, or None."""
        ...

    def list_runs(self, status: Any = None, limit: int = 100, offset: int = 0) -> list[Any]:
        """Runs, newest first."""
        ...

    def samples(
        self, run_id: str, offset: int = 0, limit: int | None = None, stride: int = 1
    ) -> tuple[list[str], np.ndarray]:
        """(columns, rows) of a run."""
        ...

    def iter_sample_batches(self, run_id: str, batch: int = 2000) -> Iterator[np.ndarray]:
        """Every row of a run in k order, in batches of shape (<= batch, C)."""
        ...

    def events(self, run_id: str) -> list[Any]:
        """The run's events in order."""
        ...


@dataclass(frozen=True)
class EventMark:
    """One event of a run, for the timeline: when, what, a short label.

    Attributes:
        t_s: simulated time it took effect [s].
        kind: 'set', 'pause', 'resume', 'stop', 'rejected', ….
        payload: its data (for 'set': the changed fields).
        label: a few characters for the timeline mark (e.g. "K", "α", "⏸").
    """

    t_s: float
    kind: str
    payload: dict[str, Any]
    label: str


_KIND_LABELS = {"pause": "⏸", "resume": "▶", "stop": "■", "rejected": "✗"}
_FIELD_LABELS = {
    "gain": "K",
    "alpha": "α",
    "target": "x_d",
    "joint_ranges_deg": "range",
    "strict_limits": "strict",
}


def event_label(kind: str, payload: dict[str, Any]) -> str:
    """A short label of an event: "K", "α", "K, α", "⏸", "■", …."""
    if kind == "set":
        names = [_FIELD_LABELS.get(k, k) for k in payload]
        return ", ".join(names) or "set"
    return _KIND_LABELS.get(kind, kind)


def qpos_of(
    model: mujoco.MjModel, theta_deg: Sequence[float] | np.ndarray, base: np.ndarray
) -> np.ndarray:
    """A qpos of ``model`` with the PA10 joints at ``theta_deg`` [deg] (the rest from ``base``)."""
    q = np.array(base, dtype=np.float64)
    for j, name in enumerate(JOINT_NAMES):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid >= 0:
            q[int(model.jnt_qposadr[jid])] = math.radians(float(theta_deg[j]))
    return q


@dataclass
class StoredRun:
    """A stored run's samples and events, read once.

    Attributes:
        run_id, status, preset: the run's identity.
        config: its configuration as it started (None if it no longer validates).
        table: its samples (every ``stride``-th cycle).
        t_s: simulated time of each sample, shape (N,) [s].
        events: its events, in order of time.
        stride: 1 = every cycle stored is held.
        features: the feature names (rows of x, x_d, e).
        n_stored: rows the store holds of the run (``n`` when ``stride`` is 1).
    """

    run_id: str
    status: str
    preset: str | None
    config: RunConfig | None
    table: SampleTable
    t_s: np.ndarray
    events: list[EventMark]
    stride: int = 1
    features: tuple[str, ...] = ("v",)
    n_stored: int = 0
    _changes: list[tuple[float, dict[str, Any]]] = field(default_factory=list, repr=False)

    @property
    def n(self) -> int:
        """Number of samples held."""
        return int(self.t_s.size)

    @property
    def duration_s(self) -> float:
        """Simulated time of the last sample [s] (0 without samples)."""
        return float(self.t_s[-1]) if self.n else 0.0

    @property
    def period_s(self) -> float:
        """Time between two held samples [s]."""
        if self.n >= 2:
            return float(self.t_s[1] - self.t_s[0])
        return self.config.control_period_s if self.config is not None else 0.034

    def index_at(self, t_s: float) -> int:
        """The last sample at or before ``t_s`` (the first one before it starts)."""
        if self.n == 0:
            raise ValueError(f"run {self.run_id} has no samples")
        i = int(np.searchsorted(self.t_s, float(t_s) + 1e-9, side="right")) - 1
        return min(max(i, 0), self.n - 1)

    def theta_deg(self, i: int) -> np.ndarray:
        """All 7 joint angles of sample ``i`` [deg]."""
        return np.array([self.table.theta_deg(j)[i] for j in range(1, 8)])

    def in_force(self, t_s: float) -> dict[str, Any]:
        """α, K and the Φ2 ranges at ``t_s``: the config's, changed by the events so far."""
        cfg = self.config
        out: dict[str, Any] = {
            "alpha": tuple(cfg.alpha) if cfg is not None else (0.0, 0.0, 0.0),
            "gain": float(cfg.gain) if cfg is not None else 0.0,
            "joint_ranges_deg": dict(cfg.joint_ranges_deg) if cfg is not None else {},
        }
        for when, payload in self._changes:
            if when > t_s + 1e-9:
                break
            for key in out:
                if key in payload:
                    out[key] = payload[key]
        out["alpha"] = tuple(float(a) for a in out["alpha"])
        out["joint_ranges_deg"] = {
            str(k): (float(v[0]), float(v[1])) for k, v in dict(out["joint_ranges_deg"]).items()
        }
        return out

    def with_rows(self, columns: Sequence[str], rows: np.ndarray) -> StoredRun:
        """This run holding ``rows`` (its posture track, in ``columns``).

        Raises:
            ValueError: no rows.
        """
        table = SampleTable(columns, rows)
        if table.n == 0:
            raise ValueError(f"run {self.run_id[:8]} has no stored samples")
        features = self.features
        if len(features) != table.m:
            features = tuple("v" if table.m == 1 else ("u", "v")[k % 2] for k in range(table.m))
        t_s = np.asarray(table["t_s"], dtype=float)
        return replace(self, table=table, t_s=t_s, features=features)

    def ranges_at(self, t_s: np.ndarray, joints: Sequence[int]) -> np.ndarray:
        """The Φ2 range of each of ``joints`` (1-based) in force at each time of ``t_s``
        [s] (`in_force`), shape (N, 2 · len(joints)): (min, max) [deg] per joint, NaN
        where it has none."""
        t = np.asarray(t_s, dtype=float)
        out = np.full((t.size, 2 * len(joints)), np.nan)
        whens = np.array([when for when, _ in self._changes], dtype=float)
        era = np.searchsorted(whens, t + 1e-9, side="right")  # changes in force at each t
        for e in np.unique(era):
            at = era == e
            ranges = self.in_force(float(t[at][0]))["joint_ranges_deg"]
            for i, j in enumerate(joints):
                rng = ranges.get(JOINT_NAMES[j - 1])
                if rng is not None:
                    out[at, 2 * i : 2 * i + 2] = rng
        return out

    def snapshot(self, i: int, model: mujoco.MjModel, base_qpos: np.ndarray) -> Snapshot:
        """The stored cycle ``i`` as a snapshot (no image; tracked points: see below).

        The stored features are the tracked points' measured coordinates (one point per
        marker point the features name, in order of first use, as a run's ``points``); a
        coordinate that is no feature (with ``v`` alone: u) is not stored, so
        ``tracked_points_px`` (and ``tracked_xy_px``, the first point) carry NaN there
        until the replay fills it from the posture's projection.
        """
        tab = self.table
        m, joints = tab.m, tab.active_joints
        n = len(joints)
        theta = self.theta_deg(i)
        x = np.array([tab[f"x_{k}_px"][i] for k in range(1, m + 1)])
        xd = np.array([tab[f"xd_{k}_px"][i] for k in range(1, m + 1)])
        e = np.array([tab[f"e_{k}_px"][i] for k in range(1, m + 1)])
        jhat = np.array([[tab.jhat(f, j)[i] for j in joints] for f in range(1, m + 1)])
        jtrue = np.array([[tab.jtrue(f, j)[i] for j in joints] for f in range(1, m + 1)])
        phi = np.array([[tab.phi(a, b)[i] for b in joints] for a in joints]).reshape(n, n)
        points = feature_points(list(self.features)) if self.features else ["center"]
        tracked_points = np.full((len(points), 2), np.nan)
        for name, value in zip(self.features, x, strict=False):
            point, axis = parse_feature(name)
            tracked_points[points.index(point), 0 if axis == "u" else 1] = value
        tracked = tracked_points[0].copy()
        t = float(self.t_s[i])
        force = self.in_force(t)
        score = tab["track_score"][i] if "track_score" in tab else math.nan
        return Snapshot(
            k=int(tab["k"][i]),
            t_s=t,
            features=self.features,
            active_joints=joints,
            theta_deg=theta,
            tau_Nm=np.array([tab.tau_Nm(j)[i] for j in range(1, 8)]),
            qpos=qpos_of(model, theta, base_qpos),
            x_px=x,
            xd_px=xd,
            e_px=e,
            tracked_xy_px=tracked,
            truth_xy_px=np.full(2, np.nan),
            tracked_points_px=tracked_points,
            truth_points_px=np.full((len(points), 2), np.nan),
            points=tuple(points),
            jhat=jhat,
            jtrue=jtrue,
            phi=phi,
            u_deg=np.array([tab.u_deg(j)[i] for j in joints]),
            track_score=float(score),
            image=None,
            joint_ranges_deg=force["joint_ranges_deg"],
            alpha=force["alpha"],
            gain=float(force["gain"]),
            method=str(getattr(self.config, "method", "adaptive_wpinv")),
        )


def stored_run_of(store: ReplayStore, run_id: str, max_rows: int = MAX_REPLAY_ROWS) -> StoredRun:
    """A stored run's record, config and events, and the stride of its posture track (every
    k-th cycle when it has more than ``max_rows``), without its rows yet (`with_rows`).

    Raises:
        KeyError: no such run.
        ValueError: the run has no samples, or is still active.
    """
    rec = store.get_run(run_id)
    if rec is None:
        raise KeyError(f"unknown run id {run_id!r}")
    status = str(getattr(rec.status, "value", rec.status))
    if status not in {s.value for s in TERMINAL_STATUSES}:
        raise ValueError(f"run {run_id[:8]} is {status}: replay shows ended runs only")
    n = int(rec.n_samples)
    if n == 0:
        raise ValueError(f"run {run_id[:8]} has no stored samples")
    try:
        config: RunConfig | None = RunConfig.model_validate(rec.config)
    except ValidationError:
        config = None
    features = tuple(
        str(f) for f in (config.features if config is not None else rec.config.get("features", []))
    )
    marks, changes = [], []
    for e in store.events(run_id):
        if e.t_s is None:
            continue
        payload = dict(e.payload or {})
        marks.append(EventMark(float(e.t_s), str(e.kind), payload, event_label(e.kind, payload)))
        if e.kind == "set":
            changes.append((float(e.t_s), payload))
    marks.sort(key=lambda m: m.t_s)
    changes.sort(key=lambda c: c[0])
    columns = list(getattr(rec, "columns", None) or ())
    return StoredRun(
        run_id=run_id,
        status=status,
        preset=rec.preset,
        config=config,
        table=SampleTable(columns, np.empty((0, len(columns)))),
        t_s=np.empty(0),
        events=marks,
        stride=max(1, math.ceil(n / max_rows)),
        features=features,
        n_stored=n,
        _changes=changes,
    )


def load_stored_run(store: ReplayStore, run_id: str, max_rows: int = MAX_REPLAY_ROWS) -> StoredRun:
    """Read a stored run for replay: its posture track (every k-th cycle when it has more
    than ``max_rows``; `stored_run_of`), the stride applied in SQL.

    Raises:
        KeyError: no such run.
        ValueError: the run has no samples, or is still active.
    """
    run = stored_run_of(store, run_id, max_rows)
    return run.with_rows(*store.samples(run_id, stride=run.stride))


def replayable_runs(store: ReplayStore, limit: int = 50) -> list[Any]:
    """The newest ended runs with samples (newest first), at most ``limit``."""
    ended = {s.value for s in TERMINAL_STATUSES}
    out = []
    for rec in store.list_runs(limit=max(limit * 2, limit)):
        status = str(getattr(rec.status, "value", rec.status))
        if status in ended and int(rec.n_samples) > 0:
            out.append(rec)
        if len(out) >= limit:
            break
    return out
