"""POST /api/configs/validate: check a configuration the way POST /api/runs would, start nothing."""

from __future__ import annotations

from typing import Any

from fastapi import APIRouter

from server.api.deps import StoreDep
from server.api.routes.presets import resolve_config
from server.api.schemas import ConfigChecked, ErrorOut, FieldErrors, RunCreate

router = APIRouter(prefix="/configs", tags=["runs"])


@router.post(
    "/validate",
    response_model=ConfigChecked,
    responses={
        400: {"model": ErrorOut, "description": "The body cannot be read (not UTF-8 / JSON)"},
        422: {"model": FieldErrors, "description": "Invalid input; 'loc' names the field"},
    },
    summary="Check a run configuration",
)
def validate_config(body: RunCreate, store: StoreDep) -> Any:
    """The full configuration ``{"preset", "overrides"}`` or ``{"config"}`` names, or 422
    with the schema's own message for each invalid field (nothing is started or stored)."""
    config, _ = resolve_config(body, store)
    return ConfigChecked(config=config)
