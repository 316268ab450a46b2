"""The run loop (:class:`ServoRun`): cycles to the end, a stop or a failure; commands in between.

The shared types live in :mod:`server.sim.types`, the live-change rules in
:mod:`server.sim.live`, the per-cycle work in :mod:`server.sim.cycle`, the sample row in
:mod:`server.sim.columns`. The names re-exported here keep older imports working.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable

import numpy as np

from core import CoreError
from server.sim.columns import sample_columns
from server.sim.config import RunConfig
from server.sim.cycle import (
    CAMERA,
    TARGET_SITE,
    Cycle,
    SnapshotParts,
    make_controller,
    make_feature_source,
)
from server.sim.features import FeatureSource
from server.sim.live import LIVE_FIELDS, jsonable_change, validate_live_change
from server.sim.plant import Plant
from server.sim.resources import SimResources
from server.sim.summary import summarize, wall_timing
from server.sim.types import Command, Event, RunResult, RunStatus, Snapshot

__all__ = [
    "CAMERA",
    "LIVE_FIELDS",
    "TARGET_SITE",
    "TIMING_CYCLES",
    "Command",
    "Event",
    "RunResult",
    "RunStatus",
    "ServoRun",
    "Snapshot",
    "make_controller",
    "make_feature_source",
    "validate_live_change",
]

TIMING_CYCLES = 36_000
"""Most recent cycles whose wall-clock timing the summary reports (~20 min real time)."""


class _WallTimes:
    """The last ``size`` wall-clock durations [s] in a fixed numpy ring (8 bytes each)."""

    def __init__(self, size: int) -> None:
        self._size = max(1, size)
        self._buf = np.empty(self._size)
        self._n = 0

    def append(self, value_s: float) -> None:
        """Record one duration, overwriting the oldest once the ring is full."""
        self._buf[self._n % self._size] = value_s
        self._n += 1

    def values(self) -> np.ndarray:
        """The recorded durations (not in time order once the ring has wrapped)."""
        return self._buf[: min(self._n, self._buf.size)]


class ServoRun:
    """One run of the visual servo. ``execute`` runs it in the calling thread.

    The thread that calls ``execute`` alone owns the MuJoCo model, data, the
    renderer and the controller. Other threads talk to it through ``submit``
    (applied at the start of the next cycle, each recorded as an event) and read
    ``snapshot`` and ``image_snapshot``.

    Args:
        config: the run configuration.
        on_samples: called with (first_k, rows (N, C)) every ``flush_every_s`` of
            wall time and at the end (e.g. to store them).
        on_event: called with each applied :class:`Event`.
        on_snapshot: called with each new :class:`Snapshot` (must be quick; the run makes
            one every cycle for it).
        on_cycle: called with (k, whether cycle k has the hand image) after every cycle
            (must be quick): a cheaper hook than ``on_snapshot`` for one that wants only
            some snapshots (it reads ``snapshot`` and ``image_snapshot`` when it does).
        image_every: attach the hand image to every N-th snapshot (0: never).
        flush_every_s: wall-clock interval of ``on_samples`` [s].
        progress: called with (k, n_cycles) after every cycle.
        resources: the compiled model and renderers to reuse (a warm start,
            :class:`server.sim.resources.SimResources`; same numbers as without).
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
        resources: SimResources | None = None,
        on_cycle: Callable[[int, bool], None] | None = None,
    ) -> None:
        self.config = config
        self._resources = resources
        self.columns = sample_columns(config)
        self._on_samples = on_samples
        self._on_event = on_event
        self._on_snapshot = on_snapshot
        self._on_cycle = on_cycle
        self._image_every = image_every
        self._flush_every_s = flush_every_s
        self._progress = progress
        self._inbox: queue.SimpleQueue[Command] = queue.SimpleQueue()
        # the latest cycle's snapshot parts and the latest with an image; the last snapshot
        # made of a cycle without an image and of one with (each with its parts)
        self._latest: SnapshotParts | None = None
        self._latest_image: SnapshotParts | None = None
        self._made: tuple[SnapshotParts, Snapshot] | None = None
        self._made_image: tuple[SnapshotParts, Snapshot] | None = None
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
        """The latest cycle's snapshot (any thread; None before the first cycle).

        Made when first asked for (or for ``on_snapshot``), not every cycle: a fast run
        without that hook makes only the snapshots someone reads.
        """
        parts = self._latest
        return None if parts is None else self._snapshot_of(parts)

    @property
    def image_snapshot(self) -> Snapshot | None:
        """The latest snapshot with the hand image (any thread; None before the first
        image, and with ``image_every`` 0). The same object as ``snapshot`` when the
        latest cycle has the image; made when first asked for, as ``snapshot``."""
        parts = self._latest_image
        return None if parts is None else self._snapshot_of(parts)

    def _snapshot_of(self, parts: SnapshotParts) -> Snapshot:
        """The snapshot of ``parts``: the one made before, if any, else a new one."""
        made = self._made_image if parts.image is not None else self._made
        if made is not None and made[0] is parts:
            return made[1]
        snap = self._cycle.snapshot(parts)
        if parts.image is not None:
            self._made_image = (parts, snap)
        else:
            self._made = (parts, snap)
        return snap

    @property
    def paused(self) -> bool:
        """True while paused."""
        return self._paused

    # --- the run ----------------------------------------------------------------
    def execute(self) -> RunResult:
        """Run to the end (or a stop, or a failure) and return the result."""
        cfg = self.config
        events: list[Event] = []
        no_rows = np.zeros((0, len(self.columns)))
        flushed = 0
        status = RunStatus.FINISHED
        reason: str | None = None
        wall0 = time.perf_counter()
        try:
            plant, source = self._plant_and_source(cfg)
            if cfg.start_deg:
                plant.reset(start_deg=cfg.start_deg)
            explore = cfg.J0_init.kind == "explore"
            controller = None if explore else make_controller(cfg)  # explore: made later
        except (ValueError, RuntimeError) as exc:
            return self._result(RunStatus.FAILED, f"setup failed: {exc}", no_rows, events, wall0)
        try:
            source.reset(plant.model, plant.data)
            cycle = Cycle(config=cfg, plant=plant, controller=controller, source=source)
            # one row per cycle, written in place (pages are touched only as the run fills them)
            rows = np.empty((cfg.n_cycles, len(self.columns)))
        except (ValueError, RuntimeError) as exc:
            source.close()
            return self._result(RunStatus.FAILED, f"setup failed: {exc}", no_rows, events, wall0)
        except MemoryError:
            source.close()
            size_mb = cfg.n_cycles * len(self.columns) * 8 / 1e6
            why = (
                f"setup failed: not enough memory for the rows ({cfg.n_cycles} cycles × "
                f"{len(self.columns)} columns, {size_mb:.0f} MB)"
            )
            return self._result(RunStatus.FAILED, why, no_rows, events, wall0)
        self._cycle = cycle
        wall0 = time.perf_counter()  # the run's wall time excludes set-up (renderer, model)
        self.started.set()
        last_flush = time.perf_counter()
        deadline = time.perf_counter()
        last_start: float | None = None
        k = 0
        # fixed for the run (a live change alters none of them): looked up once
        n_cycles, period_s, realtime = cfg.n_cycles, cfg.control_period_s, cfg.pace == "realtime"
        inbox, image_every, progress = self._inbox, self._image_every, self._progress
        on_snapshot, on_cycle = self._on_snapshot, self._on_cycle
        period_times, busy_times = self._period_s, self._busy_s
        try:
            while k < n_cycles:
                # the usual cycle finds no command
                if not inbox.empty() and self._apply_inbox(cycle, events, k * period_s):
                    status, reason = RunStatus.STOPPED, "stopped by request"
                    break
                if self._paused:
                    time.sleep(0.01)
                    deadline = time.perf_counter()
                    last_start = None
                    continue
                start = time.perf_counter()
                if last_start is not None:
                    period_times.append(start - last_start)
                last_start = start
                want_image = image_every > 0 and k % image_every == 0
                parts, lost = cycle.step(k, rows[k], want_image=want_image)
                image = parts.image is not None
                if image:
                    self._latest_image = parts
                self._latest = parts
                if on_cycle is not None:
                    on_cycle(k, image)
                if on_snapshot is not None:
                    on_snapshot(self._snapshot_of(parts))
                k += 1  # the row of cycle k - 1 is written
                if lost is not None:
                    status, reason = RunStatus.FAILED, lost
                    break
                if progress is not None:
                    progress(k, n_cycles)
                now = time.perf_counter()
                if self._on_samples is not None and now - last_flush >= self._flush_every_s:
                    self._on_samples(flushed, rows[flushed:k].copy())
                    flushed = k
                    last_flush = now
                busy_times.append(time.perf_counter() - start)
                if realtime:
                    deadline += period_s
                    delay = deadline - time.perf_counter()
                    if delay > 0:
                        time.sleep(delay)
        except (CoreError, ValueError) as exc:  # cycle k failed: its row is not kept
            t_fail = k * cfg.control_period_s
            status, reason = RunStatus.FAILED, f"numerical failure at t={t_fail:.3f} s: {exc}"
        except Exception as exc:  # a bug or a MuJoCo error: end cleanly, keep the data
            status, reason = (
                RunStatus.FAILED,
                f"internal error at cycle {k}: {type(exc).__name__}: {exc}",
            )
        finally:
            source.close()
        if self._on_samples is not None and k > flushed:
            self._on_samples(flushed, rows[flushed:k].copy())
        return self._result(
            status, reason, rows[:k] if k == len(rows) else rows[:k].copy(), events, wall0
        )

    def _plant_and_source(self, cfg: RunConfig) -> tuple[Plant, FeatureSource]:
        """A fresh plant and feature source; on the kept model and renderer if warm."""
        res = self._resources
        if res is None:
            plant = Plant(timestep_s=cfg.physics_timestep_s, active_joints=cfg.active_joints)
            return plant, make_feature_source(cfg)
        plant = res.plant(timestep_s=cfg.physics_timestep_s, active_joints=cfg.active_joints)
        renderer = None
        if cfg.feature_source == "vision":
            renderer = res.renderer(
                CAMERA, cfg.image_width_px, cfg.image_height_px, msaa=cfg.multisample
            )
        return plant, make_feature_source(cfg, renderer=renderer)

    def _result(
        self,
        status: RunStatus,
        reason: str | None,
        data: np.ndarray,
        events: list[Event],
        wall0: float,
    ) -> RunResult:
        self.wall_time_s = time.perf_counter() - wall0
        sim_s = len(data) * self.config.control_period_s
        timing = wall_timing(self._period_s.values(), self._busy_s.values())
        cycle = getattr(self, "_cycle", None)
        faults: dict[str, object] = {}
        if cycle is not None:
            faults = {
                "explore_cycles": cycle.explore_cycles,
                "J0_measured": None
                if cycle.J0_measured is None
                else [[float(v) for v in row] for row in cycle.J0_measured],
            }
        summary = summarize(self.config, self.columns, data).model_copy(
            update={
                **faults,
                "wall_time_s": self.wall_time_s,
                "realtime_factor": sim_s / self.wall_time_s if self.wall_time_s > 0 else None,
                "cycles_per_wall_s": len(data) / self.wall_time_s if self.wall_time_s > 0 else None,
                **timing,
            }
        )
        return RunResult(status, reason, self.columns, data, events, summary)

    def _apply_inbox(self, cycle: Cycle, events: list[Event], t: float) -> bool:
        """Apply queued commands before the cycle at simulated time ``t`` [s].

        Each applied command is recorded at ``t``: the first row it acts on. Returns True
        at the first stop (commands queued after it are not applied).
        """
        inbox = self._inbox
        while True:
            if inbox.empty():  # the usual cycle: no command (and no exception to catch)
                return False
            try:
                cmd = inbox.get_nowait()
            except queue.Empty:
                return False
            if cmd.kind == "stop":
                self._record(events, Event(t, "stop", {}))
                return True
            if cmd.kind in ("pause", "resume"):
                pause = cmd.kind == "pause"
                if pause != self._paused:  # pausing a paused run changes nothing: no event
                    self._paused = pause
                    self._record(events, Event(t, cmd.kind, {}))
            else:
                try:
                    cycle.apply(cmd.payload)
                except (ValueError, CoreError) as exc:
                    self._record(events, Event(t, "rejected", {"error": str(exc)}))
                else:
                    self._record(events, Event(t, "set", jsonable_change(cmd.payload)))
                    self.config = cycle.config

    def _record(self, events: list[Event], event: Event) -> None:
        events.append(event)
        if self._on_event is not None:
            self._on_event(event)
