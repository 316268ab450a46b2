"""/api/studies: start, list, inspect, cancel, resume and delete studies; tables and figures."""

from __future__ import annotations

import asyncio
import functools
import json
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Body, Depends, HTTPException, Path, Query, Request, Response, status

from server.api.deps import Mutating
from server.api.responses import BODY, E401, E422, E503, error
from server.api.routes.figures import FiguresDep
from server.api.study_schemas import (
    STUDY_ID_PATTERN,
    ResumeBody,
    ResumeOut,
    StudyCreate,
    StudyCreated,
    StudyDetail,
    StudyInfo,
    StudyList,
    StudyProgress,
    StudyRunOut,
    SweptField,
)
from server.store import StudyRecord
from server.studies.plots import AGGREGATES, PlotError, PlotRequest, check, render_plot
from server.studies.service import StudyService
from server.studies.spec import StudyInvalid, StudySpec, path_unit
from server.studies.table import StudyTable, latest_by_index, metric_names

router = APIRouter(prefix="/studies", tags=["studies"])

_E404 = error("Unknown study id")
_E409 = error("The study is in the wrong state")
_PNG: dict[int | str, dict[str, Any]] = {
    200: {"content": {"image/png": {}}, "description": "The figure as a PNG image"},
    404: _E404,
    422: E422,
    429: {"description": "Too many figures are being rendered: retry (Retry-After)"},
}


def studies_of(request: Request) -> StudyService:
    """The app's study service (started by the lifespan)."""
    service: StudyService = request.app.state.studies
    return service


async def get_studies(request: Request) -> StudyService:
    """:func:`studies_of` as a dependency (``async``: no thread hand-off for it)."""
    return studies_of(request)


StudiesDep = Annotated[StudyService, Depends(get_studies)]
StudyId = Annotated[
    str,
    Path(
        pattern=STUDY_ID_PATTERN,
        description="Study id: 32 lowercase hex digits, as returned by POST /api/studies",
    ),
]


def _refuse(exc: StudyInvalid, prefix: list[str | int]) -> Any:
    detail = [{**i, "loc": [*prefix, *i["loc"]]} for i in exc.issues]
    raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=detail)


def _info(service: StudyService, record: StudyRecord) -> dict[str, Any]:
    return {
        "id": record.id,
        "name": record.name,
        "status": record.status,
        "backend": record.backend,
        "n_runs": record.n_runs,
        "created_at": record.created_at,
        "started_at": record.started_at,
        "ended_at": record.ended_at,
        "reason": record.reason,
        "progress": StudyProgress(**service.progress(record.id)),
    }


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=StudyCreated,
    dependencies=Mutating,
    responses={
        **BODY,
        422: E422,
        503: E503,
    },
    summary="Start a study",
)
def create_study(body: StudyCreate, studies: StudiesDep, response: Response) -> Any:
    """Validate a study (every run's config, the run count and the server's limits) and
    start it. An invalid combination is refused (422) with the field and the values named;
    nothing runs then. Each run is an ordinary stored run (GET /api/runs?study=<id>)."""
    try:
        study_id, n_runs = studies.create(body.spec(), body.backend)
    except StudyInvalid as exc:
        _refuse(exc, ["body"])
    response.headers["Location"] = f"/api/studies/{study_id}"
    return StudyCreated(id=study_id, n_runs=n_runs, status=studies.get(study_id).status)


@router.get("", response_model=StudyList, responses={422: E422}, summary="List studies")
def list_studies(
    studies: StudiesDep,
    limit: Annotated[int, Query(ge=1, le=1000, description="Page size [-]")] = 100,
    offset: Annotated[int, Query(ge=0, le=1_000_000_000, description="Studies to skip [-]")] = 0,
) -> Any:
    """Studies, newest first, with their progress."""
    records = studies.store.list_studies(limit=limit, offset=offset)
    return StudyList(
        studies=[StudyInfo(**_info(studies, r)) for r in records], offset=offset, limit=limit
    )


@router.get(
    "/{study_id}",
    response_model=StudyDetail,
    responses={404: _E404, 422: E422},
    summary="One study: status, progress, its runs",
)
def get_study(
    study_id: StudyId,
    studies: StudiesDep,
    limit: Annotated[int, Query(ge=1, le=10_000, description="Runs per page [-]")] = 1000,
    offset: Annotated[int, Query(ge=0, le=10_000, description="Runs to skip [-]")] = 0,
) -> Any:
    """Status, progress and, per run, its parameters, status and summary (a page)."""
    record = studies.get(study_id)
    spec = StudySpec.model_validate(record.spec)
    store = studies.store
    points = store.study_points(study_id)
    runs = store.study_runs(study_id)
    latest = latest_by_index(runs)
    page = []
    for p in points[offset : offset + limit]:
        run = latest.get(int(p["index"]))
        page.append(
            StudyRunOut(
                index=p["index"],
                point=p["point"],
                repeat=p["repeat"],
                seed=p.get("seed"),
                params=p.get("params") or {},
                run_id=run.id if run else None,
                status=run.status.value if run else "pending",
                reason=run.reason if run else None,
                summary=run.summary if run else None,
            )
        )
    ordered = [latest.get(int(p["index"])) for p in points]
    return StudyDetail(
        **_info(studies, record),
        spec=record.spec,
        swept=[SweptField(path=p, unit=path_unit(p)) for p in spec.swept()],
        metrics=metric_names(ordered),
        runs=page,
        offset=offset,
        limit=limit,
    )


@router.post(
    "/{study_id}/cancel",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=StudyInfo,
    dependencies=Mutating,
    responses={401: E401, 404: _E404, 409: _E409},
    summary="Cancel a study",
)
def cancel_study(study_id: StudyId, studies: StudiesDep) -> Any:
    """No more runs start; the runs under way stop (``stopped``); the study ends
    ``cancelled`` with every ended run kept. 409 when it has ended already."""
    studies.cancel(study_id)
    return StudyInfo(**_info(studies, studies.get(study_id)))


@router.post(
    "/{study_id}/resume",
    status_code=status.HTTP_202_ACCEPTED,
    response_model=ResumeOut,
    dependencies=Mutating,
    responses={**BODY, 404: _E404, 409: _E409, 422: E422},
    summary="Resume a study",
)
def resume_study(
    study_id: StudyId,
    studies: StudiesDep,
    body: Annotated[ResumeBody | None, Body()] = None,
) -> Any:
    """Run only what is missing: the points without a run, or whose run was stopped or
    interrupted (and, with ``retry_failed``, failed). Their old partial runs are deleted.
    409 while the study is queued or running."""
    options = body or ResumeBody()
    try:  # the store's forget hook drops the deleted runs' and the study's figures
        n = studies.resume(study_id, retry_failed=options.retry_failed)
    except StudyInvalid as exc:
        _refuse(exc, ["body", "spec"])
    return ResumeOut(id=study_id, status=studies.get(study_id).status, n_runs=n)


@router.delete(
    "/{study_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    dependencies=Mutating,
    responses={401: E401, 404: _E404, 409: _E409},
    summary="Delete a study with its runs",
)
def delete_study(study_id: StudyId, studies: StudiesDep) -> Response:
    """Delete an ended study and all its runs (409 while it or one of its runs is active).

    The store's forget hook drops the study's and its runs' cached figures and models."""
    studies.delete(study_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get(
    "/{study_id}/table",
    responses={
        200: {
            "description": "One row per run: index, point, repeat, the swept fields, seed, "
            "status, run_id, then the summary metrics; units in the header ('name [unit]')",
            "content": {"text/csv": {}, "application/json": {}},
        },
        404: _E404,
        422: E422,
    },
    summary="The study's table",
)
def study_table(
    study_id: StudyId,
    studies: StudiesDep,
    format: Annotated[Literal["csv", "json"], Query(description="csv | json")] = "csv",
) -> Response:
    """The table (runs not yet handed out are listed as ``pending``, without metrics)."""
    table = studies.table(study_id)
    if format == "json":
        body = json.dumps(table.to_json(), allow_nan=False, separators=(",", ":"))
        return Response(body, media_type="application/json")
    headers = {"Content-Disposition": f'attachment; filename="study-{study_id}.csv"'}
    return Response(table.to_csv(), media_type="text/csv; charset=utf-8", headers=headers)


def _draw(req: PlotRequest, table: StudyTable) -> bytes:
    """The PNG (runs in a figure process: a top-level function, picklable)."""
    return render_plot(table, req)


@router.get(
    "/{study_id}/figures/{name}.png",
    response_class=Response,
    responses=_PNG,
    summary="A heat map or line plot of a metric over swept fields",
)
async def study_figure(
    study_id: StudyId,
    name: Annotated[
        Literal["heatmap", "lines"],
        Path(description="'heatmap': metric over x × y; 'lines': metric over x, a line per y"),
    ],
    request: Request,
    figures: FiguresDep,
    metric: Annotated[
        str | None,
        Query(max_length=100, description="Metric (a table column, e.g. motion_share.s2)"),
    ] = None,
    x: Annotated[str | None, Query(max_length=100, description="Swept field on x")] = None,
    y: Annotated[
        str | None,
        Query(max_length=100, description="heatmap: swept field on y; lines: one line per value"),
    ] = None,
    agg: Annotated[
        Literal["mean", "median", "min", "max"],
        Query(description=f"How runs sharing a cell combine: {' | '.join(AGGREGATES)}"),
    ] = "mean",
    width_px: Annotated[int, Query(ge=320, le=2400, description="Image width [px]")] = 960,
    height_px: Annotated[int, Query(ge=200, le=2400, description="Image height [px]")] = 600,
) -> Response:
    """Defaults: metric ``final_error_px``, x the first swept field, y the second (lines:
    none). Runs sharing a cell (repeats, other swept fields) are combined by ``agg``.
    Figures of ended studies are cached."""
    studies = studies_of(request)

    def look() -> tuple[StudyRecord, bool]:
        record = studies.get(study_id)
        return record, not record.status.active and not studies.is_active(study_id)

    record, ended = await asyncio.to_thread(look)  # store reads: off the event loop
    spec = StudySpec.model_validate(record.spec)
    swept = spec.swept()
    x = x or (swept[0] if swept else "")
    if y is None and name == "heatmap" and len(swept) > 1:
        y = next(p for p in swept if p != x)
    req = PlotRequest(
        name=name,
        metric=metric or "final_error_px",
        x=x,
        y=y,
        agg=agg,
        width_px=width_px,
        height_px=height_px,
        title=f"{record.name}: {metric or 'final_error_px'}",
    )
    key = ("study", study_id, name, req.metric, x, y, agg, width_px, height_px)
    cached = figures.cache.get(key) if ended else None
    if cached is not None:
        return Response(cached, media_type="image/png", headers={"Cache-Control": "no-cache"})
    drawn_end: list[str | None] = []  # the study's end as load() saw it, before its table
    drawn_runs: list[str] = []  # the runs the table shows (one per point)

    def load() -> StudyTable:
        drawn_end.append(studies.get(study_id).ended_at)  # a resume clears it, its end resets it
        table = studies.table(study_id)
        drawn_runs.extend(r for r in table.column("run_id") if r)
        try:
            check(table, req)
        except PlotError as exc:
            raise HTTPException(
                422, detail=[{"loc": ["query", exc.field], "msg": str(exc), "type": "value_error"}]
            ) from exc
        return table

    def keep(png: bytes) -> None:
        runs_now = {r.id for r in studies.store.study_runs(study_id)}
        figures.cache.put(key, png, frozenset(runs_now | set(drawn_runs) | {study_id}))
        # kept first, then checked: a resume or delete meanwhile drops it (or this does),
        # also one that has run the missing points and ended since load() (a new end), and
        # a delete of a run it shows that came before the put (its forget found nothing)
        now = studies.store.get_study(study_id)
        if (
            now is None
            or now.status.active
            or studies.is_active(study_id)
            or now.ended_at != drawn_end[0]
            or any(studies.store.get_run(run_id) is None for run_id in drawn_runs)
        ):
            figures.cache.drop_run(study_id)

    png = await figures.render(load, functools.partial(_draw, req))
    if ended:
        await asyncio.to_thread(keep, png)
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-cache"})


__all__ = ["get_studies", "router", "studies_of"]
