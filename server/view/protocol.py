"""What the live view needs from the run manager (a subset of ``server.manager.RunManager``)."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Protocol

from server.sim.config import RunConfig
from server.sim.types import Snapshot

__all__ = ["RunManagerLike"]


class RunManagerLike(Protocol):
    """The run-manager methods the view calls (``server.manager.RunManager``; docs/CONTRACTS.md).

    Every control of the view goes through these, the same path as the REST
    routes, so each change is validated now, applied at the next control cycle
    and recorded as an event of the run.
    """

    def submit(self, config: RunConfig, preset: str | None = None) -> str:
        """Queue a new run; return its id."""
        ...

    def stop(self, run_id: str) -> None:
        """Stop a queued or running run."""
        ...

    def pause(self, run_id: str) -> None:
        """Pause a running run at the next cycle."""
        ...

    def resume(self, run_id: str) -> None:
        """Resume a paused run at the next cycle."""
        ...

    def patch(self, run_id: str, changes: dict[str, Any]) -> RunConfig:
        """Change live fields of a running run; return the new config."""
        ...

    def live_run_id(self) -> str | None:
        """The running realtime run, else the newest running run, else None."""
        ...

    def snapshot(self, run_id: str | None = None) -> Snapshot | None:
        """The latest snapshot of a run (default: the live run)."""
        ...

    def image_snapshot(self, run_id: str | None = None) -> Snapshot | None:
        """The latest snapshot of a running run that carries a hand image."""
        ...

    def current_config(self, run_id: str) -> RunConfig | None:
        """A running run's config with every accepted live change, else None."""
        ...

    def is_paused(self, run_id: str) -> bool:
        """True while a running run is paused."""
        ...

    def is_active(self, run_id: str) -> bool:
        """Whether the run is queued or running."""
        ...

    def subscribe(self, callback: Callable[[str, str], None]) -> None:
        """Call ``callback(run_id, status)`` on every status change."""
        ...
