"""The control cycle: observe → ServoController.step → command → advance → record."""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Literal

import mujoco
import numpy as np

from core import (
    CoreError,
    JacobianEstimator,
    Observation,
    ServoController,
    StepRecord,
)
from server.sim.camera import image_jacobian_px_per_deg
from server.sim.columns import sample_columns
from server.sim.config import JOINT_NAMES, RunConfig, Target
from server.sim.features import FeatureObservation, FeatureSource, ProjectionSource, VisionSource
from server.sim.plant import Plant
from server.sim.summary import summarize, wall_timing

CAMERA = "hand_camera"
TARGET_SITE = "target_marker"

EndStatus = Literal["finished", "stopped", "failed"]

TIMING_CYCLES = 36_000
"""Most recent cycles whose wall-clock timing the summary reports (~20 min real time)."""


class _WallTimes:
    """The last ``size`` wall-clock durations [s] in a fixed numpy ring (8 bytes each)."""

    def __init__(self, size: int) -> None:
        self._buf = np.empty(max(1, size))
        self._n = 0

    def append(self, value_s: float) -> None:
        """Record one duration, overwriting the oldest once the ring is full."""
        self._buf[self._n % self._buf.size] = value_s
        self._n += 1

    def values(self) -> np.ndarray:
        """The recorded durations (not in time order once the ring has wrapped)."""
        return self._buf[: min(self._n, self._buf.size)]


@dataclass(frozen=True)
class Snapshot:
    """The latest cycle, published for the live view and the API (read-only arrays).

    Attributes:
        k: cycle index; t_s: simulated time [s].
        theta_deg: all 7 joint angles [deg]; tau_Nm: all 7 torques [N·m].
        qpos: MuJoCo qpos (for drawing the arm); x_px, xd_px, e_px: features [px].
        tracked_xy_px / truth_xy_px: measured and projected (u, v) point [px].
        jhat, jtrue: Ĵ and the true Jacobian, (m, n) [px/deg]; phi: Φ (n, n).
        u_deg: command (n,) [deg]; track_score: tracker score [-].
        image: latest hand image (H, W, 3) uint8, or None.
    """

    k: int
    t_s: float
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
    active_joints: tuple[int, ...] = ()
    joint_ranges_deg: dict[str, tuple[float, float]] = field(default_factory=dict)
    alpha: tuple[float, float, float] = (0.0, 0.0, 0.0)
    gain: float = 0.0


@dataclass(frozen=True)
class Event:
    """A timestamped change applied at a cycle boundary."""

    t_s: float
    kind: str
    payload: dict[str, Any]


@dataclass
class RunResult:
    """How a run ended and what it recorded."""

    status: EndStatus
    reason: str | None
    columns: list[str]
    rows: np.ndarray
    events: list[Event]
    summary: dict[str, Any]


@dataclass(frozen=True)
class Command:
    """A change requested from another thread, applied at the next cycle.

    kinds: ``set`` (payload: any of gain, alpha, target, joint_ranges_deg,
    strict_limits), ``stop``, ``pause``, ``resume``.
    """

    kind: Literal["set", "stop", "pause", "resume"]
    payload: dict[str, Any] = field(default_factory=dict)


LIVE_FIELDS = ("gain", "alpha", "target", "joint_ranges_deg", "strict_limits")
"""RunConfig fields that may change while a run is running."""


def validate_live_change(config: RunConfig, changes: dict[str, Any]) -> RunConfig:
    """Return ``config`` with ``changes`` applied, validated as a whole.

    Raises:
        ValueError: a field that cannot change live (named), or an invalid value
            (pydantic's ValidationError names the field).
    """
    for key in changes:
        if key not in LIVE_FIELDS:
            raise ValueError(f"{key}: cannot be changed while a run is running")
    data = config.model_dump()
    data.update(changes)
    new = RunConfig.model_validate(data)
    new.target.value_px(0.0, [0.0] * len(new.features))  # a schedule the loop can evaluate
    return new


def make_feature_source(config: RunConfig) -> FeatureSource:
    """The feature source named by ``config.feature_source``."""
    w, h = config.image_width_px, config.image_height_px
    if config.feature_source == "projection":
        return ProjectionSource(
            CAMERA, TARGET_SITE, w, h, config.noise_px, config.latency_frames, config.seed
        )
    t = config.tracker
    return VisionSource(
        CAMERA,
        TARGET_SITE,
        w,
        h,
        t.template_size_px,
        t.search_margin_px,
        t.lost_threshold,
        config.noise_px,
        config.latency_frames,
        config.seed,
    )


def make_controller(config: RunConfig) -> ServoController:
    """The core controller built from a config (the controller sees nothing else)."""
    W = None if config.W_diag is None else np.diag(config.W_diag)
    est = JacobianEstimator(
        np.array(config.J0),
        rho=config.rho,
        W=W,
        mode=config.estimator,
        forgetting=config.forgetting,
    )
    return ServoController(
        est,
        gain=config.gain,
        alpha=config.alpha,
        joint_ranges_deg=_ranges(config),
        eps2=config.eps2,
        eps3=config.eps3,
        epsilon=config.epsilon,
        phi2_cap=config.phi2_cap,
        strict_limits=config.strict_limits,
    )


def _ranges(config: RunConfig) -> list[tuple[float, float] | None]:
    return [config.joint_ranges_deg.get(name) for name in config.active_joint_names]


class ServoRun:
    """One run of the visual servo. ``execute`` runs it in the calling thread.

    The thread that calls ``execute`` alone owns the MuJoCo model, data, the
    renderer and the controller. Other threads talk to it through ``submit``
    (applied at the start of the next cycle, each recorded as an event) and read
    ``snapshot``.

    Args:
        config: the run configuration.
        on_samples: called with (first_k, rows (N, C)) every ``flush_every_s`` of
            wall time and at the end (e.g. to store them).
        on_event: called with each applied :class:`Event`.
        on_snapshot: called with each new :class:`Snapshot` (must be quick).
        image_every: attach the hand image to every N-th snapshot (0: never).
        flush_every_s: wall-clock interval of ``on_samples`` [s].
        progress: called with (k, n_cycles) after every cycle.
    """

    def __init__(
        self,
        config: RunConfig,
        *,
        on_samples: Callable[[int, np.ndarray], None] | None = None,
        on_event: Callable[[Event], None] | None = None,
        on_snapshot: Callable[[Snapshot], None] | None = None,
        image_every: int = 3,
        flush_every_s: float = 0.5,
        progress: Callable[[int, int], None] | None = None,
    ) -> None:
        self.config = config
        self.columns = sample_columns(config)
        self._on_samples = on_samples
        self._on_event = on_event
        self._on_snapshot = on_snapshot
        self._image_every = image_every
        self._flush_every_s = flush_every_s
        self._progress = progress
        self._inbox: queue.SimpleQueue[Command] = queue.SimpleQueue()
        self._snapshot: Snapshot | None = None
        self._paused = False
        self.wall_time_s = 0.0
        self.started = threading.Event()
        timed = min(config.n_cycles, TIMING_CYCLES)
        self._period_s = _WallTimes(timed)  # between cycle starts
        self._busy_s = _WallTimes(timed)  # cycle start to before its sleep

    # --- thread-safe API ------------------------------------------------------
    def submit(self, command: Command) -> None:
        """Queue a command for the next cycle boundary (any thread)."""
        self._inbox.put(command)

    def stop(self) -> None:
        """Ask the run to end as ``stopped`` at the next cycle boundary."""
        self.submit(Command("stop"))

    @property
    def snapshot(self) -> Snapshot | None:
        """The latest published snapshot (any thread)."""
        return self._snapshot

    @property
    def paused(self) -> bool:
        """True while paused."""
        return self._paused

    # --- the run ----------------------------------------------------------------
    def execute(self) -> RunResult:
        """Run to the end (or a stop, or a failure) and return the result."""
        cfg = self.config
        events: list[Event] = []
        rows: list[np.ndarray] = []
        flushed = 0
        status: EndStatus = "finished"
        reason: str | None = None
        wall0 = time.perf_counter()
        try:
            plant = Plant(timestep_s=cfg.physics_timestep_s, active_joints=cfg.active_joints)
            controller = make_controller(cfg)
            source = make_feature_source(cfg)
        except (ValueError, RuntimeError) as exc:
            return self._result("failed", f"setup failed: {exc}", [], events, wall0)
        try:
            source.reset(plant.model, plant.data)
        except (ValueError, RuntimeError) as exc:
            source.close()
            return self._result("failed", f"setup failed: {exc}", [], events, wall0)
        cycle = _Cycle(cfg, plant, controller, source)
        wall0 = time.perf_counter()  # the run's wall time excludes set-up (renderer, model)
        self.started.set()
        last_flush = time.perf_counter()
        deadline = time.perf_counter()
        last_start: float | None = None
        k = 0
        try:
            while k < cfg.n_cycles:
                stop = self._apply_inbox(cycle, events, k * cfg.control_period_s)
                if stop:
                    status, reason = "stopped", "stopped by request"
                    break
                if self._paused:
                    time.sleep(0.01)
                    deadline = time.perf_counter()
                    last_start = None
                    continue
                start = time.perf_counter()
                if last_start is not None:
                    self._period_s.append(start - last_start)
                last_start = start
                row, snap, lost = cycle.step(k, want_image=self._want_image(k))
                rows.append(row)
                self._snapshot = snap
                if self._on_snapshot is not None:
                    self._on_snapshot(snap)
                if lost is not None:
                    status, reason = "failed", lost
                    break
                k += 1
                if self._progress is not None:
                    self._progress(k, cfg.n_cycles)
                now = time.perf_counter()
                if self._on_samples is not None and now - last_flush >= self._flush_every_s:
                    self._on_samples(flushed, np.array(rows[flushed:]))
                    flushed = len(rows)
                    last_flush = now
                self._busy_s.append(time.perf_counter() - start)
                if cfg.pace == "realtime":
                    deadline += cfg.control_period_s
                    delay = deadline - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
        except CoreError as exc:
            t_fail = k * cfg.control_period_s
            status, reason = "failed", f"numerical failure at t={t_fail:.3f} s: {exc}"
        except Exception as exc:  # a bug or a MuJoCo error: end cleanly, keep the data
            status, reason = "failed", f"internal error at cycle {k}: {type(exc).__name__}: {exc}"
        finally:
            source.close()
        if self._on_samples is not None and len(rows) > flushed:
            self._on_samples(flushed, np.array(rows[flushed:]))
        return self._result(status, reason, rows, events, wall0)

    def _want_image(self, k: int) -> bool:
        return self._image_every > 0 and k % self._image_every == 0

    def _result(
        self,
        status: EndStatus,
        reason: str | None,
        rows: list[np.ndarray],
        events: list[Event],
        wall0: float,
    ) -> RunResult:
        self.wall_time_s = time.perf_counter() - wall0
        data = np.array(rows) if rows else np.zeros((0, len(self.columns)))
        summary = summarize(self.config, self.columns, data)
        summary["wall_time_s"] = self.wall_time_s
        sim_s = len(rows) * self.config.control_period_s
        summary["realtime_factor"] = sim_s / self.wall_time_s if self.wall_time_s > 0 else None
        summary.update(wall_timing(self._period_s.values(), self._busy_s.values()))
        return RunResult(status, reason, self.columns, data, events, summary)

    def _apply_inbox(self, cycle: _Cycle, events: list[Event], t: float) -> bool:
        """Apply queued commands before the cycle at simulated time ``t`` [s].

        Each applied command is recorded at ``t``: the first row it acts on. Returns True
        at the first stop (commands queued after it are not applied).
        """
        while True:
            try:
                cmd = self._inbox.get_nowait()
            except queue.Empty:
                return False
            if cmd.kind == "stop":
                self._record(events, Event(t, "stop", {}))
                return True
            if cmd.kind in ("pause", "resume"):
                self._paused = cmd.kind == "pause"
                self._record(events, Event(t, cmd.kind, {}))
            else:
                try:
                    cycle.apply(cmd.payload)
                except (ValueError, CoreError) as exc:
                    self._record(events, Event(t, "rejected", {"error": str(exc)}))
                else:
                    self._record(events, Event(t, "set", _jsonable(cmd.payload)))
                    self.config = cycle.config

    def _record(self, events: list[Event], event: Event) -> None:
        events.append(event)
        if self._on_event is not None:
            self._on_event(event)


def _jsonable(payload: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in payload.items():
        out[key] = value.model_dump() if isinstance(value, Target) else value
    return out


class _Cycle:
    """The per-cycle work, owned by the run's thread."""

    def __init__(
        self,
        config: RunConfig,
        plant: Plant,
        controller: ServoController,
        source: FeatureSource,
    ) -> None:
        self.config = config
        self.plant = plant
        self.controller = controller
        self.source = source
        self.axes = [0 if f == "u" else 1 for f in config.features]
        self.active_idx = [j - 1 for j in config.active_joints]
        self.dofs = [plant.joint_dof(j) for j in config.active_joints]
        self.t_s = 0.0
        self.initial_px: list[float] | None = None

    def apply(self, changes: dict[str, Any]) -> None:
        new = validate_live_change(self.config, changes)
        if "gain" in changes:
            self.controller.set_gain(new.gain)
        if "alpha" in changes:
            self.controller.set_alpha(new.alpha)
        if "joint_ranges_deg" in changes:
            self.controller.set_joint_ranges(_ranges(new))
        if "strict_limits" in changes:
            self.controller.strict_limits = new.strict_limits
        self.config = new

    def step(self, k: int, *, want_image: bool) -> tuple[np.ndarray, Snapshot, str | None]:
        cfg, plant = self.config, self.plant
        m, d = plant.model, plant.data
        self.t_s = k * cfg.control_period_s
        mujoco.mj_forward(m, d)
        fo: FeatureObservation = self.source.observe(m, d)
        x = fo.xy_px[self.axes]
        if self.initial_px is None:
            self.initial_px = [float(v) for v in fo.truth_xy_px[self.axes]]
        xd = np.array(cfg.target.value_px(self.t_s, self.initial_px))
        theta = plant.theta_deg()
        tau = plant.tau_Nm()
        try:
            jtrue = image_jacobian_px_per_deg(
                m, d, CAMERA, TARGET_SITE, self.dofs, cfg.image_width_px, cfg.image_height_px
            )[self.axes]
        except ValueError:  # the marker is behind the camera: no ground truth
            jtrue = np.full((len(self.axes), len(self.dofs)), np.nan)
        track_err = float(np.linalg.norm(fo.xy_px - fo.truth_xy_px))
        lost: str | None = None
        if fo.lost or not np.all(np.isfinite(x)):
            lost = (
                f"target lost at t={self.t_s:.3f} s (tracker score {fo.score:.3f}, "
                f"threshold {cfg.tracker.lost_threshold})"
            )
            rec = None
        else:
            obs = Observation(
                features_px=x,
                target_px=xd,
                theta_deg=theta[self.active_idx],
                tau_Nm=tau[self.active_idx],
                period_s=cfg.control_period_s,
            )
            rec = self.controller.step(obs)
        n = len(self.active_idx)
        u_sent = self._sent(rec) if rec is not None else np.zeros(n)
        row = self._row(k, x, xd, theta, tau, rec, u_sent, jtrue, fo.score, track_err)
        snap = Snapshot(
            k=k,
            t_s=self.t_s,
            theta_deg=theta,
            tau_Nm=tau,
            qpos=d.qpos.copy(),
            x_px=x,
            xd_px=xd,
            e_px=x - xd,
            tracked_xy_px=fo.xy_px.copy(),
            truth_xy_px=fo.truth_xy_px.copy(),
            jhat=rec.jhat if rec is not None else np.full((len(x), n), np.nan),
            jtrue=jtrue,
            phi=rec.phi if rec is not None else np.full((n, n), np.nan),
            u_deg=u_sent,
            track_score=fo.score,
            image=fo.image if want_image else None,
            active_joints=tuple(cfg.active_joints),
            joint_ranges_deg=dict(cfg.joint_ranges_deg),
            alpha=cfg.alpha,
            gain=cfg.gain,
        )
        if rec is not None:
            plant.command_velocity(u_sent / cfg.control_period_s)
            plant.advance(cfg.control_period_s)
        return row, snap, lost

    def _sent(self, rec: StepRecord) -> np.ndarray:
        """The displacement the servos can execute this period [deg] (velocity limits).

        When a limit clips the controller's u, the controller is told, so the next Ĵ
        update and Φ2's direction use the motion actually commanded.
        """
        T = self.config.control_period_s
        cap = self.plant.velocity_limit_deg_s()[self.active_idx] * T
        sent = np.clip(rec.u_deg, -cap, cap)
        if not np.array_equal(sent, rec.u_deg):
            self.controller.replace_last_command(sent)
        return sent

    def _row(
        self,
        k: int,
        x: np.ndarray,
        xd: np.ndarray,
        theta: np.ndarray,
        tau: np.ndarray,
        rec: StepRecord | None,
        u_sent: np.ndarray,
        jtrue: np.ndarray,
        score: float,
        track_err: float,
    ) -> np.ndarray:
        n = len(self.active_idx)
        parts: list[Any] = [[k, self.t_s]]
        parts.append(np.column_stack([x, xd, x - xd]).ravel())
        parts.append(np.column_stack([theta, tau]).ravel())
        if rec is None:
            parts += [np.full(n, np.nan), np.full(len(x) * n, np.nan)]
        else:
            parts += [u_sent, rec.jhat.ravel()]
        parts.append(jtrue.ravel())
        parts.append(np.full(n * n, np.nan) if rec is None else rec.phi.ravel())
        parts.append([score, track_err])
        return np.concatenate([np.asarray(p, dtype=np.float64) for p in parts])


__all__ = [
    "JOINT_NAMES",
    "LIVE_FIELDS",
    "Command",
    "Event",
    "RunResult",
    "ServoRun",
    "Snapshot",
    "make_controller",
    "make_feature_source",
    "validate_live_change",
]
