"""/api/presets: the paper's three cases (built in) and configurations saved by users.

Saved presets live in the run store's database (they survive a restart); built-in names
cannot be taken, and built-in presets cannot be deleted. ``resolve_config`` turns a
``{"preset", "overrides"}`` or ``{"config"}`` body into the configuration it names (used
by POST /api/runs and POST /api/configs/validate).
"""

from __future__ import annotations

from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Response, status
from pydantic import ValidationError

from server.api.deps import Mutating, StoreDep
from server.api.errors import unprocessable
from server.api.responses import E400, E401, E422, error
from server.api.schemas import (
    PRESET_NAME_PATTERN,
    PresetCreate,
    PresetOut,
    RunCreate,
)
from server.sim.config import PRESETS, RunConfig
from server.store import PresetExists, PresetRecord, RunStore

router = APIRouter(prefix="/presets", tags=["presets"])

_E404 = error("No preset of that name")
PresetName = Annotated[
    str, Path(max_length=64, description="A built-in preset (case1 | case2 | case3) or a saved one")
]


def _saved_out(rec: PresetRecord) -> PresetOut:
    config: RunConfig | dict[str, Any]
    problem = None
    try:
        config = RunConfig.model_validate(rec.config)
    except ValidationError as exc:  # saved under an older schema
        config, problem = dict(rec.config), f"no longer valid: {exc.error_count()} error(s)"
    return PresetOut(
        name=rec.name,
        description=rec.description,
        config=config,
        builtin=False,
        created_at=rec.created_at,
        problem=problem,
    )


def known_names(store: RunStore) -> list[str]:
    """Every preset name: the built-in ones, then the saved ones."""
    return [*PRESETS, *(p.name for p in store.list_presets())]


def base_config(store: RunStore, name: str) -> dict[str, Any]:
    """The configuration (as a dict) of a built-in or saved preset.

    Raises:
        KeyError: no such preset (the message lists the known ones).
    """
    if name in PRESETS:
        return PRESETS[name][1].model_dump()
    rec = store.get_preset(name)
    if rec is None:
        raise KeyError(f"unknown preset {name!r}: use one of {', '.join(known_names(store))}")
    return dict(rec.config)


def resolve_config(body: RunCreate, store: RunStore) -> tuple[RunConfig, list[str | int]]:
    """The configuration a run-creation body names, and the loc prefix of its fields.

    Raises:
        HTTPException: 422 naming the field (an unknown preset, an invalid override).
    """
    if body.config is not None:
        return body.config, ["body", "config"]
    name = body.preset or ""
    try:
        base = base_config(store, name)
    except KeyError as exc:
        unprocessable(exc, ["body"], "preset")
    base.update(body.overrides)
    prefix: list[str | int] = ["body", "overrides"]
    try:
        return RunConfig.model_validate(base), prefix
    except ValidationError as exc:
        unprocessable(exc, prefix)


@router.get("", response_model=list[PresetOut], summary="All presets")
def list_presets(store: StoreDep) -> list[PresetOut]:
    """The built-in presets (the paper's cases), then the saved ones (oldest first)."""
    builtin = [PresetOut(name=n, description=d, config=c) for n, (d, c) in PRESETS.items()]
    return builtin + [_saved_out(rec) for rec in store.list_presets()]


@router.get("/{name}", response_model=PresetOut, responses={404: _E404}, summary="One preset")
def get_preset(name: PresetName, store: StoreDep) -> PresetOut:
    """One preset by name: case1 | case2 | case3, or a saved one."""
    if name in PRESETS:
        description, config = PRESETS[name]
        return PresetOut(name=name, description=description, config=config)
    rec = store.get_preset(name)
    if rec is None:
        raise HTTPException(
            status.HTTP_404_NOT_FOUND,
            detail=f"unknown preset {name!r}: use one of {', '.join(known_names(store))}",
        )
    return _saved_out(rec)


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=PresetOut,
    dependencies=Mutating,
    responses={
        400: E400,
        401: E401,
        409: error("A preset of that name exists"),
        422: E422,
    },
    summary="Save a preset",
)
def save_preset(body: PresetCreate, store: StoreDep, response: Response) -> PresetOut:
    """Save a full configuration under a new name (delete the old one to replace it)."""
    try:
        rec = store.save_preset(body.name, body.description, body.config.model_dump(mode="json"))
    except PresetExists as exc:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"{exc}: delete it first or choose another name",
        ) from exc
    response.headers["Location"] = f"/api/presets/{rec.name}"
    return _saved_out(rec)


@router.delete(
    "/{name}",
    status_code=status.HTTP_204_NO_CONTENT,
    dependencies=Mutating,
    responses={
        401: E401,
        404: _E404,
        409: error("A built-in preset (cannot be deleted)"),
    },
    summary="Delete a saved preset",
)
def delete_preset(name: PresetName, store: StoreDep) -> Response:
    """Delete a saved preset; the built-in ones stay."""
    if name in PRESETS:
        raise HTTPException(
            status.HTTP_409_CONFLICT, detail=f"{name!r} is a built-in preset: it cannot be deleted"
        )
    if not store.delete_preset(name):
        raise HTTPException(status.HTTP_404_NOT_FOUND, detail=f"no saved preset named {name!r}")
    return Response(status_code=status.HTTP_204_NO_CONTENT)


__all__ = ["PRESET_NAME_PATTERN", "base_config", "known_names", "resolve_config", "router"]
