"""Figure routes: PNG plots of one run and of several runs overlaid (matplotlib, server-side)."""

from __future__ import annotations

import math
from typing import Annotated, Any

from fastapi import APIRouter, HTTPException, Path, Query, Response

from server.api.deps import RunId, StoreDep
from server.figures import MAX_COMPARE, FigureKind, RunSeries, render
from server.store import RunRecord, RunStore

router = APIRouter(prefix="/api", tags=["figures"])

_PNG: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/png": {}}, "description": "The figure as a PNG image"}
}
_HEADERS = {"Cache-Control": "no-cache"}


KindPath = Annotated[
    FigureKind,
    Path(
        description="'joints': θ [deg] with ranges; 'error': x, x_d, e [px]; "
        "'jacobian': Ĵ vs J [px/deg]"
    ),
]
WidthQuery = Annotated[int, Query(ge=320, le=2400, description="Image width [px]")]
HeightQuery = Annotated[int, Query(ge=200, le=2400, description="Image height [px]")]


MAX_FIGURE_ROWS = 4000
"""Rows a figure loads at most per run: longer runs are decimated in SQL (memory bound)."""


def _label(run: RunRecord) -> str:
    """Legend text of a run: short id, preset, α and K."""
    cfg = run.config
    alpha = ", ".join(f"{float(a):g}" for a in cfg.get("alpha", ()))
    return f"{run.id[:8]} {run.preset or 'custom'} α=({alpha}) K={cfg.get('gain', '?')}"


def _series(store: RunStore, run_id: str) -> RunSeries:
    """The stored samples of ``run_id``; HTTP 404 if no run has this id."""
    run = store.get_run(run_id)
    if run is None:
        raise HTTPException(status_code=404, detail=f"unknown run id {run_id!r}")
    stride = max(1, math.ceil(run.n_samples / MAX_FIGURE_ROWS))
    columns, rows = store.samples(run_id, stride=stride)
    return RunSeries(columns=columns, rows=rows, config=run.config, label=_label(run))


@router.get(
    "/runs/{run_id}/figures/{kind}.png",
    response_class=Response,
    responses={**_PNG, 404: {"description": "Unknown run id"}},
    summary="A figure of one run",
)
def run_figure_png(
    run_id: RunId,
    kind: KindPath,
    store: StoreDep,
    width_px: WidthQuery = 960,
    height_px: HeightQuery = 540,
) -> Response:
    """PNG figure ``kind`` of one run from its stored samples (so far, if it still runs).

    ``joints``: angles of the active joints [deg] vs t [s] with their Φ2 ranges shaded;
    ``error``: feature x, target x_d and error e [px]; ``jacobian``: Ĵ vs true J [px/deg].
    """
    series = _series(store, run_id)
    title = {
        "joints": "Joint angles θ [deg]",
        "error": "Image feature x, target x_d, error e = x − x_d [px]",
        "jacobian": "Ĵ (estimate) vs J (true) [px/deg]",
    }[kind]
    png = render(
        kind, [series], title=f"{series.label}: {title}", width_px=width_px, height_px=height_px
    )
    return Response(content=png, media_type="image/png", headers=_HEADERS)


@router.get(
    "/compare.png",
    response_class=Response,
    responses={**_PNG, 404: {"description": "An unknown run id"}},
    summary="A figure of several runs overlaid",
)
def compare_png(
    store: StoreDep,
    ids: Annotated[
        str, Query(description=f"Comma-separated run ids, 2 … {MAX_COMPARE} distinct ones")
    ],
    kind: Annotated[FigureKind, Query(description="joints | error | jacobian")] = "error",
    width_px: WidthQuery = 960,
    height_px: HeightQuery = 540,
) -> Response:
    """PNG figure ``kind`` with the given runs overlaid, one colour per run."""
    wanted = list(dict.fromkeys(part.strip() for part in ids.split(",") if part.strip()))
    if not 2 <= len(wanted) <= MAX_COMPARE:
        raise HTTPException(
            status_code=422,
            detail=[
                {
                    "loc": ["query", "ids"],
                    "msg": f"give 2 … {MAX_COMPARE} distinct run ids, got {len(wanted)}",
                    "type": "value_error",
                }
            ],
        )
    series = [_series(store, run_id) for run_id in wanted]
    png = render(kind, series, width_px=width_px, height_px=height_px)
    return Response(content=png, media_type="image/png", headers=_HEADERS)


__all__ = ["router"]
