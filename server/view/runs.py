"""Which run the view follows, its status, and what is known of its configuration."""

from __future__ import annotations

import threading
from dataclasses import dataclass

from server.sim.config import RunConfig
from server.sim.types import ACTIVE_STATUSES, RunStatus, Snapshot
from server.view.protocol import RunManagerLike

__all__ = ["ENDED", "LIVE_STATUSES", "NONE", "PAUSED", "RunCatalog", "RunState", "button_states"]

PAUSED = "paused"
"""The view's own status: a running run that is paused (the store says ``running``)."""
ENDED = "ended"
"""The view's own status: a run that ended, its end status unknown."""
NONE = "none"
"""The view's own status: no run is followed."""

LIVE_STATUSES = (*sorted(ACTIVE_STATUSES), PAUSED)
"""Statuses in which a run can still be stopped (RunStatus's active ones, and paused)."""


@dataclass(frozen=True)
class RunState:
    """What the view shows about the followed run.

    Attributes:
        run_id: the followed run, or None.
        status: 'none', 'queued', 'running', 'paused', or the end status
            ('finished', 'stopped', 'failed', 'interrupted', 'ended' when unknown).
        snapshot: its latest snapshot, or None.
        config: its configuration when known (started here, or from the store).
        preset: the preset it was started from, when known.
    """

    run_id: str | None = None
    status: str = NONE
    snapshot: Snapshot | None = None
    config: RunConfig | None = None
    preset: str | None = None

    @property
    def live(self) -> bool:
        """True while the run is queued, running or paused."""
        return self.status in LIVE_STATUSES


def button_states(status: str) -> dict[str, bool]:
    """Which run buttons are enabled in a status (start, pause, resume, stop, reset)."""
    live = status in LIVE_STATUSES
    return {
        "start": not live,
        "pause": status == RunStatus.RUNNING,
        "resume": status == PAUSED,
        "stop": live,
        "reset": True,
    }


class RunCatalog:
    """Presets and configs of runs, as far as the view knows them (thread-safe).

    Runs started from the GUI are remembered at submit; others are looked up
    once in the manager's store (``manager.store.get_run``), if it has one.
    """

    def __init__(self, manager: RunManagerLike) -> None:
        self._manager = manager
        self._lock = threading.Lock()
        self._known: dict[str, tuple[str | None, RunConfig | None]] = {}
        self._status: dict[str, str] = {}

    def remember(self, run_id: str, preset: str | None, config: RunConfig) -> None:
        """Record the preset and (current) config of a run."""
        with self._lock:
            self._known[run_id] = (preset, config)

    def update_config(self, run_id: str, config: RunConfig) -> None:
        """Record a run's config after a live change."""
        with self._lock:
            preset = self._known.get(run_id, (None, None))[0]
            self._known[run_id] = (preset, config)

    def lookup(self, run_id: str) -> tuple[str | None, RunConfig | None]:
        """(preset, config) of a run; (None, None) when unknown."""
        with self._lock:
            if run_id in self._known:
                return self._known[run_id]
        found: tuple[str | None, RunConfig | None] = (None, None)
        store = getattr(self._manager, "store", None)
        get_run = getattr(store, "get_run", None)
        if callable(get_run):
            try:
                rec = get_run(run_id)
                if rec is not None:
                    found = (rec.preset, RunConfig.model_validate(rec.config))
            except Exception:  # an unreadable record: show the run without its config
                found = (None, None)
        with self._lock:
            self._known[run_id] = found
        return found

    def on_status(self, run_id: str, status: str) -> None:
        """Manager subscription callback: remember each run's latest status."""
        with self._lock:
            self._status[run_id] = status

    def status(self, run_id: str) -> str | None:
        """The last status the manager reported for a run."""
        with self._lock:
            return self._status.get(run_id)
