"""GET /api/health: liveness, load and limits."""

from __future__ import annotations

import functools
from importlib.metadata import PackageNotFoundError, version

from fastapi import APIRouter, Request

from server.api.deps import ManagerDep, SettingsDep
from server.api.schemas import Health, Limits

router = APIRouter(prefix="/health", tags=["health"])


@functools.cache
def _version() -> str:
    """The installed version, read once (``importlib.metadata`` parses the METADATA file on
    every call: a third of a health request's CPU)."""
    try:
        return version("pa10-servo")
    except PackageNotFoundError:  # running from a source tree that is not installed
        return "0+unknown"


@router.get("", response_model=Health, summary="Liveness, load and limits")
async def health(request: Request, manager: ManagerDep, settings: SettingsDep) -> Health:
    """The server answers; how many runs wait and run; what it accepts.

    Answered on the event loop (no worker thread), so it never waits behind figure
    renders, exports or other requests.
    """
    counts = manager.counts()
    view_on = getattr(request.app.state, "view", None) is not None
    return Health(
        status="ok",
        version=_version(),
        queued=counts["queued"],
        running=counts["running"],
        live_run_id=manager.live_run_id(),
        view=view_on,
        view_port=settings.view_port if view_on else None,
        auth_required=settings.token is not None,
        limits=Limits(
            max_parallel=settings.max_parallel,
            max_queue=settings.max_queue,
            max_duration_s=settings.max_duration_s,
            max_samples=settings.max_samples,
            max_request_bytes=settings.max_request_bytes,
            max_study_runs=settings.max_study_runs,
            max_study_samples=settings.max_study_samples,
        ),
    )
