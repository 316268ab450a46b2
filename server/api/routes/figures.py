"""Figure routes: PNG plots of one run and of several runs overlaid (matplotlib, server-side)."""

from __future__ import annotations

import asyncio
import functools
import re
from collections.abc import Callable
from typing import Annotated, Any

from fastapi import APIRouter, Depends, HTTPException, Path, Query, Request, Response

from server.api.deps import RunId, StoreDep
from server.api.figure_service import FigureRowsCache, FigureService
from server.api.schemas import RUN_ID_PATTERN
from server.figure_rows import FigureRows, figure_rows
from server.figures import MAX_COMPARE, MAX_SIZE_PX, FigureKind, RunSeries, render, run_label
from server.store import RunStore

router = APIRouter(prefix="/api", tags=["figures"])

_PNG: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/png": {}}, "description": "The figure as a PNG image"}
}
_HEADERS = {"Cache-Control": "no-cache"}
_E429 = {"description": "Too many figures are being rendered: retry (Retry-After)"}
_ID = re.compile(RUN_ID_PATTERN.strip("^$"))


KindPath = Annotated[
    FigureKind,
    Path(
        description="'joints': θ [deg] of every active joint with its range; 'error': x, "
        "x_d, e [px] per feature; 'jacobian': Ĵ vs J [px/deg], an m × n grid; 'effort': "
        "motion share [%] and torque [N·m] per joint"
    ),
]
WidthQuery = Annotated[
    int | None,
    Query(
        ge=320,
        le=MAX_SIZE_PX,
        description="Image width [px]; default: grows with the features m and joints n",
    ),
]
HeightQuery = Annotated[
    int | None,
    Query(
        ge=200,
        le=MAX_SIZE_PX,
        description="Image height [px]; default: grows with the features m and joints n",
    ),
]


RUN_TITLES: dict[str, str] = {
    "joints": "Joint angles θ [deg]",
    "error": "Image feature x, target x_d, error e = x − x_d [px]",
    "jacobian": "Ĵ (estimate) vs J (true) [px/deg]",
    "effort": "Motion share [%] and servo torque [N·m] per joint",
}
"""Title of a run's figure by kind (after the run's label)."""


def _series(
    store: RunStore,
    run_id: str,
    kept: FigureRowsCache | None = None,
    n_rows: int | None = None,
) -> RunSeries:
    """The stored samples of ``run_id``; HTTP 404 if no run has this id.

    ``kept``: where an ended run's rows are kept once read from the store, for its other
    figures (None: read them every time). ``n_rows``: only the first this many rows (None:
    every stored row), so that figures asked for one after another show the same cycles
    of a running run."""
    since = kept.mark() if kept is not None else 0  # before the record: a forget after it
    found_run = store.run_with_events(run_id)
    if found_run is None:
        raise HTTPException(status_code=404, detail=f"unknown run id {run_id!r}")
    run, events = found_run
    changes = [e.payload for e in events if e.kind == "set"]  # live changes of α, K, …
    n = run.n_samples if n_rows is None else min(n_rows, run.n_samples)

    def read() -> FigureRows:
        # a long run streamed into buckets of cycles, each bucket's extremes kept: at most
        # MAX_FIGURE_ROWS rows and one batch held, and no one-cycle peak lost before drawing
        return figure_rows(store, run_id, run.columns, n)

    if kept is None or n < run.n_samples:  # a part of the run: never kept
        found = read()
    else:  # a running run's rows grow: read again each time, never kept
        version = (run.ended_at, run.n_samples, tuple(run.columns or ()))
        found = kept.load(run_id, version, read, ended=not run.status.active, since=since)
    summary = run.summary if not run.status.active and n == run.n_samples else None
    return RunSeries(
        columns=found.columns,
        rows=found.rows,
        config=run.config,
        label=run_label(run.id, run.preset, run.config, changes),
        summary=summary,
        totals=found.totals,
    )


async def get_figures(request: Request) -> FigureService:
    """The app's figure service (its threads, limit and cache); a default one for an app
    whose lifespan made none (e.g. a bare app with only this router), its cache
    subscribed to the app's store's forget hook."""
    service: FigureService | None = getattr(request.app.state, "figures", None)
    if service is None:
        service = request.app.state.figures = FigureService(2, 32_000_000)
        store: RunStore | None = getattr(request.app.state, "store", None)
        if store is not None:
            store.add_forget_hook(service.forget)
    return service


FiguresDep = Annotated[FigureService, Depends(get_figures)]


def _draw(
    kind: FigureKind,
    title: str | None,
    width_px: int | None,
    height_px: int | None,
    series: list[RunSeries],
) -> bytes:
    """The PNG (runs in a figure process: a top-level function, picklable)."""
    if title is not None:
        title = f"{series[0].label}: {title}"
    return render(kind, series, title=title, width_px=width_px, height_px=height_px)


async def _png(
    service: FigureService,
    store: RunStore,
    run_ids: list[str],
    key: tuple[Any, ...],
    draw: Callable[[list[RunSeries]], bytes],
    n_rows: int | None = None,
) -> Response:
    """The figure of ``run_ids`` (cached once every run has ended), drawn off the loop;
    ``n_rows``: only each run's first this many rows (see :func:`_series`)."""
    cached = service.cache.get(key)
    if cached is not None:
        return Response(content=cached, media_type="image/png", headers=_HEADERS)
    ended = False

    def load() -> list[RunSeries]:
        nonlocal ended
        records = [store.get_run(run_id) for run_id in run_ids]
        series = [_series(store, run_id, service.rows, n_rows) for run_id in run_ids]
        ended = all(r is not None and not r.status.active for r in records)
        return series

    def keep(png: bytes) -> None:
        # kept first, then checked: a delete that hid a run before the check is seen
        # here, one after it drops the entry it finds (DELETE drops a run's figures last)
        service.cache.put(key, png, frozenset(run_ids))
        for run_id in run_ids:
            if store.get_run(run_id) is None:
                service.cache.drop_run(run_id)

    png = await service.render(load, draw)
    if ended:
        await asyncio.to_thread(keep, png)  # store reads: off the event loop
    return Response(content=png, media_type="image/png", headers=_HEADERS)


@router.get(
    "/runs/{run_id}/figures/{kind}.png",
    response_class=Response,
    responses={**_PNG, 404: {"description": "Unknown run id"}, 429: _E429},
    summary="A figure of one run",
)
async def run_figure_png(
    run_id: RunId,
    kind: KindPath,
    store: StoreDep,
    figures: FiguresDep,
    width_px: WidthQuery = None,
    height_px: HeightQuery = None,
    n: Annotated[
        int | None,
        Query(
            ge=0,
            description="Draw only the run's first n samples (cycles); default: every "
            "stored one. The dashboard gives a running run's n_samples, so that its four "
            "figures, asked for one after another, end at the same time",
        ),
    ] = None,
) -> Response:
    """PNG figure ``kind`` of one run from its stored samples (so far, if it still runs).

    ``joints``: the angle of every active joint [deg] vs t [s] with its Φ2 range;
    ``error``: feature x, target x_d and error e [px], a row per feature; ``jacobian``:
    Ĵ vs true J [px/deg], one panel per entry (m × n); ``effort``: each joint's share of
    the commanded motion [%], its RMS and peak torque [N·m] and both over time. Without
    ``width_px``/``height_px`` the size grows with the run's m features and n joints. At
    most ``max_figure_renders`` figures are rendered at once (429 beyond); figures of
    ended runs are cached.
    """
    title = RUN_TITLES[kind]
    key = ("run", kind, run_id, width_px, height_px, n)
    draw = functools.partial(_draw, kind, title, width_px, height_px)
    return await _png(figures, store, [run_id], key, draw, n_rows=n)


@router.get(
    "/compare.png",
    response_class=Response,
    responses={**_PNG, 404: {"description": "An unknown run id"}, 429: _E429},
    summary="A figure of several runs overlaid",
)
async def compare_png(
    store: StoreDep,
    figures: FiguresDep,
    ids: Annotated[
        str,
        Query(
            max_length=MAX_COMPARE * 40,
            description=f"Comma-separated run ids, 2 … {MAX_COMPARE} distinct ones",
        ),
    ],
    kind: Annotated[FigureKind, Query(description="joints | error | jacobian | effort")] = "error",
    width_px: WidthQuery = None,
    height_px: HeightQuery = None,
) -> Response:
    """PNG figure ``kind`` with the given runs overlaid, one colour per run (limits as for
    one run's figure)."""
    wanted = list(dict.fromkeys(part.strip() for part in ids.split(",") if part.strip()))
    problem = None
    if not 2 <= len(wanted) <= MAX_COMPARE:
        problem = f"give 2 … {MAX_COMPARE} distinct run ids, got {len(wanted)}"
    elif not all(_ID.fullmatch(run_id) for run_id in wanted):
        problem = "run ids are 32 lowercase hex digits"
    if problem is not None:
        raise HTTPException(
            status_code=422,
            detail=[{"loc": ["query", "ids"], "msg": problem, "type": "value_error"}],
        )

    key = ("compare", kind, *wanted, width_px, height_px)
    draw = functools.partial(_draw, kind, None, width_px, height_px)
    return await _png(figures, store, wanted, key, draw)


__all__ = ["FiguresDep", "get_figures", "router"]
