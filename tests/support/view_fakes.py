"""A small stand-in for the run manager that runs real ServoRuns in threads (for the view tests)."""

from __future__ import annotations

import contextlib
import threading
import uuid
from collections.abc import Callable, Iterator
from types import SimpleNamespace
from typing import TYPE_CHECKING, Any

import mujoco
import numpy as np

from server.sim.config import RunConfig, preset
from server.sim.live import validate_live_change
from server.sim.run import ServoRun
from server.sim.types import Command, Event, Snapshot
from server.view.geoms import body_poses

if TYPE_CHECKING:
    from server.view import LiveView


class FakeRunNotRunningError(RuntimeError):
    """Like the manager's RunNotRunning (409)."""


class FakeStore:
    """Just ``get_run`` of the RunStore: the preset and submitted config of a run."""

    def __init__(self, manager: FakeManager) -> None:
        self._manager = manager

    def get_run(self, run_id: str) -> SimpleNamespace | None:
        run = self._manager.runs.get(run_id)
        if run is None:
            return None
        config = self._manager.submitted[run_id].model_dump(mode="json")
        return SimpleNamespace(id=run_id, preset=self._manager.presets[run_id], config=config)


class FakeManager:
    """The RunManager contract, minimally: every run starts at once in its own thread."""

    def __init__(self, image_every: int = 2) -> None:
        self.image_every = image_every
        self.runs: dict[str, ServoRun] = {}
        self.status: dict[str, str] = {}
        self.events: dict[str, list[Event]] = {}
        self.presets: dict[str, str | None] = {}
        self.submitted: dict[str, RunConfig] = {}
        self.current: dict[str, RunConfig] = {}
        self.image_snaps: dict[str, Snapshot] = {}
        self.store = FakeStore(self)
        self.calls: list[tuple[str, Any]] = []
        self._subs: list[Callable[[str, str], None]] = []
        self._threads: list[threading.Thread] = []
        self._lock = threading.Lock()

    def _set_status(self, run_id: str, status: str) -> None:
        self.status[run_id] = status
        for cb in list(self._subs):
            cb(run_id, status)

    def submit(self, config: RunConfig, preset: str | None = None) -> str:
        run_id = uuid.uuid4().hex
        self.calls.append(("submit", config))
        self.events[run_id] = []

        def keep_image(snap: Snapshot) -> None:
            if snap.image is not None:
                self.image_snaps[run_id] = snap

        run = ServoRun(
            config,
            image_every=self.image_every,
            on_event=self.events[run_id].append,
            on_snapshot=keep_image,
        )
        with self._lock:
            self.runs[run_id] = run
            self.presets[run_id] = preset
            self.submitted[run_id] = config
            self.current[run_id] = config
        self._set_status(run_id, "queued")

        def work() -> None:
            self._set_status(run_id, "running")
            result = run.execute()
            self._set_status(run_id, result.status)

        thread = threading.Thread(target=work, daemon=True)
        self._threads.append(thread)
        thread.start()
        run.started.wait(120)
        return run_id

    def _running(self, run_id: str) -> ServoRun:
        if self.status.get(run_id) != "running":
            raise FakeRunNotRunningError(f"run {run_id} is not running")
        return self.runs[run_id]

    def stop(self, run_id: str) -> None:
        self.calls.append(("stop", run_id))
        self._running(run_id).stop()

    def pause(self, run_id: str) -> None:
        self.calls.append(("pause", run_id))
        self._running(run_id).submit(Command("pause"))

    def resume(self, run_id: str) -> None:
        self.calls.append(("resume", run_id))
        self._running(run_id).submit(Command("resume"))

    def patch(self, run_id: str, changes: dict[str, Any]) -> RunConfig:
        self.calls.append(("patch", changes))
        run = self._running(run_id)
        config = validate_live_change(self.current[run_id], changes)
        run.submit(Command("set", changes))
        self.current[run_id] = config
        return config

    def live_run_id(self) -> str | None:
        with self._lock:
            running = [r for r, s in self.status.items() if s == "running"]
        return running[-1] if running else None

    def snapshot(self, run_id: str | None = None) -> Snapshot | None:
        run_id = run_id or self.live_run_id()
        return None if run_id is None else self.runs[run_id].snapshot

    def image_snapshot(self, run_id: str | None = None) -> Snapshot | None:
        run_id = run_id or self.live_run_id()
        if run_id is None or self.status.get(run_id) != "running":
            return None
        return self.image_snaps.get(run_id)

    def current_config(self, run_id: str) -> RunConfig | None:
        if self.status.get(run_id) != "running":
            return None
        return self.current[run_id]

    def is_paused(self, run_id: str) -> bool:
        return self.status.get(run_id) == "running" and self.runs[run_id].paused

    def is_active(self, run_id: str) -> bool:
        return self.status.get(run_id) in ("queued", "running")

    def subscribe(self, callback: Callable[[str, str], None]) -> None:
        self._subs.append(callback)

    def shutdown(self) -> None:
        for run_id, status in list(self.status.items()):
            if status == "running":
                self.runs[run_id].stop()
        for thread in self._threads:
            thread.join(120)


def quick_config(**overrides: object) -> RunConfig:
    """A real-time case-3 run, long enough to outlast any test on a busy machine (600 s):
    the test stops it, or the manager's shutdown does."""
    base: dict[str, object] = {"pace": "realtime", "duration_s": 600.0}
    base.update(overrides)
    return preset("case3", base)


def pose_drawn(view: LiveView, qpos: np.ndarray) -> bool:
    """Whether the view's body frames hold the pose of ``qpos``, by viser's own rule.

    Viser keeps a frame's position (orientation) when the new one is within
    ``np.allclose(new, held)`` of it (rtol 1e-5, atol 1e-8), and the view sends nothing
    for a body within that of what it holds: that is how near the frames come, in that
    order of the arguments (the tolerance scales with the second).
    """
    poses = body_poses(view.model, mujoco.MjData(view.model), qpos)
    return all(
        np.allclose(poses.pos_m[b], frame.position) and np.allclose(poses.wxyz[b], frame.wxyz)
        for b, frame in enumerate(view.scene.frames.handles)
    )


@contextlib.contextmanager
def fake_live_view(**settings: Any) -> Iterator[tuple[LiveView, FakeManager]]:
    """A live view on a free loopback port over a new FakeManager (``settings``: more
    ViewSettings); the view, then the manager, shut down at the end of the block."""
    from server.view import ViewSettings, create_live_view

    manager = FakeManager()
    view = create_live_view(manager, ViewSettings(port=0, **settings))
    try:
        yield view, manager
    finally:
        view.close()
        manager.shutdown()
