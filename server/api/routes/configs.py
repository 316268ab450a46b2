"""POST /api/configs/validate: check a configuration the way POST /api/runs would, start nothing."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.api.deps import StoreDep
from server.api.responses import E400, E422
from server.api.routes.presets import resolve_config
from server.api.schemas import ConfigChecked, RunCreate

router = APIRouter(prefix="/configs", tags=["runs"])


@router.post(
    "/validate",
    response_model=ConfigChecked,
    responses={400: E400, 422: E422},
    summary="Check a run configuration",
)
def validate_config(body: RunCreate, store: StoreDep) -> Any:
    """The full configuration ``{"preset", "overrides"}`` or ``{"config"}`` names, or 422
    with the schema's own message for each invalid field (nothing is started or stored)."""
    config, _ = resolve_config(body, store)
    return ConfigChecked(config=config)
