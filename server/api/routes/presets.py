"""GET /api/presets: the paper's three cases with their full configurations."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, status

from server.api.schemas import ErrorOut, PresetOut
from server.sim.config import PRESETS

router = APIRouter(prefix="/presets", tags=["presets"])


@router.get("", response_model=list[PresetOut], summary="All presets")
def list_presets() -> list[PresetOut]:
    """Name, description and full configuration of each preset."""
    return [PresetOut(name=n, description=d, config=c) for n, (d, c) in PRESETS.items()]


@router.get(
    "/{name}",
    response_model=PresetOut,
    responses={404: {"model": ErrorOut, "description": "Unknown preset"}},
    summary="One preset",
)
def get_preset(name: str) -> PresetOut:
    """One preset by name (case1 | case2 | case3)."""
    if name not in PRESETS:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"unknown preset {name!r}: use one of {', '.join(PRESETS)}",
        )
    description, config = PRESETS[name]
    return PresetOut(name=name, description=description, config=config)
