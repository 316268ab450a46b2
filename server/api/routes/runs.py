"""/api/runs: start, list, inspect, change live, stop, download and delete runs."""

from __future__ import annotations

import asyncio
import json
import logging
import threading
from collections import OrderedDict
from collections.abc import Generator, Iterator
from typing import Annotated, Any, Literal

import numpy as np
from fastapi import APIRouter, HTTPException, Query, Response, status
from fastapi.responses import StreamingResponse
from pydantic import BaseModel, TypeAdapter, ValidationError
from starlette.background import BackgroundTask
from starlette.types import Message, Send

from server.api.deps import ManagerDep, Mutating, RunId, SettingsDep, StoreDep
from server.api.errors import unprocessable
from server.api.forget_log import ForgetLog
from server.api.responses import BODY, E401, E422, E503, error
from server.api.routes.presets import resolve_config
from server.api.schemas import (
    EventOut,
    LiveParams,
    LiveState,
    ParamsAccepted,
    RunCreate,
    RunCreated,
    RunDetail,
    RunInfo,
    RunList,
    RunState,
    SamplesPage,
)
from server.camera_image import camera_png
from server.export import (
    column_units,
    iter_csv_chunks,
    iter_json_chunks,
    iter_npz_chunks,
    run_meta,
    to_jsonable,
)
from server.manager import LimitExceeded, RunManager
from server.sim.config import RunConfig
from server.sim.live import LIVE_FIELDS
from server.sim.summary import RunSummary
from server.sim.types import RunStatus
from server.store import EventRecord, RunNotFound, RunRecord, RunStore

log = logging.getLogger(__name__)

router = APIRouter(prefix="/runs", tags=["runs"])

_MAX_OFFSET = 1_000_000_000
_E404 = error("Unknown run id")
_E409 = error("The run is in the wrong state")


MAX_BUILT_EXPORTS = 2
"""JSON/NPZ exports streamed at the same time (each spools its run to a temporary file
beside the database and formats it column by column: bounded memory, but CPU-bound)."""
_BUILT_EXPORTS = threading.BoundedSemaphore(MAX_BUILT_EXPORTS)
MAX_CSV_STREAMS = 4
"""CSV exports streamed at the same time (each holds a worker thread while it streams)."""
_CSV_STREAMS = threading.BoundedSemaphore(MAX_CSV_STREAMS)


class ClientStalled(Exception):  # noqa: N818 - reads as the condition
    """A download's client took no chunk within the send timeout."""


class _TimedStreamingResponse(StreamingResponse):
    """A StreamingResponse whose every send must complete within ``send_timeout_s``.

    uvicorn waits for a client's socket to drain before it sends more, without end: a
    client that stops reading (a zero TCP window) would hold its export slot forever, and
    four of them every CSV slot. Past the timeout the response gives its slot back
    (``background``) and raises `ClientStalled`, so uvicorn closes the connection (the
    client sees an incomplete body, never a short file)."""

    send_timeout_s = 60.0

    async def stream_response(self, send: Send) -> None:
        timeout = self.send_timeout_s

        async def timed(message: Message) -> None:
            try:
                await asyncio.wait_for(send(message), timeout)
            except TimeoutError:
                raise ClientStalled(f"the client took no data for {timeout:g} s") from None

        try:
            await super().stream_response(timed)
        except ClientStalled:
            if self.background is not None:
                await self.background()
            raise


def _streamed(
    chunks: Iterator[bytes],
    slot: threading.BoundedSemaphore,
    media_type: str,
    headers: dict[str, str],
    send_timeout_s: float = 60.0,
) -> StreamingResponse:
    """Stream ``chunks``, giving ``slot`` back once when they end, fail or the client goes
    (or stops reading for ``send_timeout_s``: `_TimedStreamingResponse`).

    Starlette stops iterating when the client disconnects but never closes the iterator,
    so a ``finally`` in it would run only when the generator is garbage-collected; the
    background task (run after the response, a disconnect included) closes it at once.
    """
    lock = threading.Lock()
    held = [True]

    def give_back() -> None:
        with lock:
            if not held[0]:
                return
            held[0] = False
        slot.release()

    def body() -> Generator[bytes]:
        try:
            yield from chunks
        finally:
            give_back()

    stream = body()

    def finish() -> None:
        try:
            stream.close()  # closes ``chunks`` too (temporary files, store reads)
        except ValueError:  # still executing in a worker thread: it releases when done
            return
        give_back()

    response = _TimedStreamingResponse(
        stream, media_type=media_type, headers=headers, background=BackgroundTask(finish)
    )
    response.send_timeout_s = send_timeout_s
    return response


def _record(store: RunStore, run_id: str) -> RunRecord:
    rec = store.get_run(run_id)
    if rec is None:
        raise RunNotFound(f"unknown run id {run_id!r}")
    return rec


def _stored_config(rec: RunRecord) -> RunConfig | dict[str, Any]:
    """The run's config; as stored when it no longer validates (an older schema)."""
    try:
        return RunConfig.model_validate(rec.config)
    except ValidationError:
        return dict(rec.config)


def _stored_summary(rec: RunRecord) -> RunSummary | None:
    """The run's summary; None (logged) if a stored one no longer validates."""
    if rec.summary is None:
        return None
    try:
        return RunSummary.model_validate(rec.summary)
    except ValidationError:
        log.warning("run %s: its stored summary does not validate; not shown", rec.id)
        return None


_Models = tuple[RunConfig | dict[str, Any], RunSummary | None]
"""A run's validated stored config (as stored if it no longer validates) and summary."""


class _StoredModels:
    """Each run's stored config and summary, validated once per process (bounded LRU).

    A run's stored config never changes and its summary is written once, with its
    ``ended_at``: an entry holds the ``ended_at`` it was made for and is used only while
    the run's record has the same. The models are shared between requests and never
    modified. The store's forget hook (:meth:`drop`, subscribed by the app) removes a
    run's entry when the run is deleted or ends; an entry made from a record read before
    its run was forgotten is not kept (:meth:`mark`, then ``get(record, since=mark)``).
    """

    def __init__(self, size: int = 1024, forgotten: int = 4096) -> None:
        self._size = size  # a page of GET /api/runs: at most 1000
        self._lock = threading.Lock()
        self._items: OrderedDict[str, tuple[str | None, _Models]] = OrderedDict()
        self._forgotten = ForgetLog(forgotten)

    def mark(self) -> int:
        """The drops so far: take it before reading the records handed to :meth:`get`."""
        with self._lock:
            return self._forgotten.count

    def get(self, rec: RunRecord, since: int) -> _Models:
        """The run's models (validated now if not cached); kept unless the run was
        forgotten after ``since`` (a :meth:`mark` taken before ``rec`` was read)."""
        with self._lock:
            hit = self._items.get(rec.id)
            if hit is not None and hit[0] == rec.ended_at:
                self._items.move_to_end(rec.id)
                return hit[1]
        models = (_stored_config(rec), _stored_summary(rec))  # outside the lock
        with self._lock:
            if self._forgotten.since(rec.id, since):
                return models  # forgotten since the record was read: not kept
            self._items[rec.id] = (rec.ended_at, models)
            self._items.move_to_end(rec.id)
            while len(self._items) > self._size:
                self._items.popitem(last=False)
        return models

    def drop(self, run_id: str) -> None:
        """Forget a run's entry (the store's forget hook: deleted, or ended)."""
        with self._lock:
            self._items.pop(run_id, None)
            self._forgotten.record(run_id)

    def __contains__(self, run_id: object) -> bool:
        with self._lock:
            return run_id in self._items


_MODELS = _StoredModels()


def forget_stored_models(run_id: str) -> None:
    """Drop a run's validated config and summary from this process's cache (a
    :data:`server.store.ForgetHook`: the app subscribes it to its store)."""
    _MODELS.drop(run_id)


def _json(adapter: TypeAdapter[Any], value: BaseModel) -> Response:
    """``value`` as the JSON body FastAPI makes for its ``response_model`` (the same bytes).

    The models are built with ``model_construct`` from parts validated already (the
    stored config and summary once per run, the live config when it was accepted), so
    neither the handler nor FastAPI's response check validates a RunConfig again.
    """
    return Response(adapter.dump_json(value, by_alias=True), media_type="application/json")


def _status(rec: RunRecord, manager: RunManager) -> tuple[RunStatus, str | None]:
    """The run's status and reason, including an end the store could not take (full disk)."""
    if rec.status.active and not manager.is_active(rec.id):
        unstored = manager.ended_unstored(rec.id)
        if unstored is not None:
            return unstored
        stored = manager.store.get_run(rec.id)  # the retry may have just stored the end
        if stored is not None:
            return stored.status, stored.reason
    if rec.status is RunStatus.QUEUED:
        return rec.status, manager.queued_reason(rec.id) or rec.reason
    return rec.status, rec.reason


def _info_fields(rec: RunRecord, manager: RunManager, since: int) -> dict[str, Any]:
    """RunInfo's fields of a stored run (validated parts only; ``since``: the models
    cache's mark taken before ``rec`` was read)."""
    status, reason = _status(rec, manager)
    config, summary = _MODELS.get(rec, since)
    return {
        "id": rec.id,
        "preset": rec.preset,
        "status": status,
        "created_at": rec.created_at,
        "started_at": rec.started_at,
        "ended_at": rec.ended_at,
        "reason": reason,
        "n_samples": rec.n_samples,
        "config": config,
        "summary": summary,
        "study_id": rec.study_id,
        "study_point": rec.study_point,
    }


def _live(manager: RunManager, run_id: str) -> LiveState | None:
    config = manager.current_config(run_id)  # validated when it was accepted
    if config is None:
        return None
    snap = manager.snapshot(run_id)
    return LiveState.model_construct(
        paused=manager.is_paused(run_id),
        k=snap.k if snap is not None else None,
        t_s=snap.t_s if snap is not None else None,
        config=config,
    )


def _event(e: EventRecord) -> EventOut:
    payload = to_jsonable(e.payload)
    return EventOut.model_construct(
        seq=e.seq, t_s=e.t_s, wall_time=e.wall_time, kind=e.kind, payload=payload
    )


_RUN_LIST = TypeAdapter(RunList)
_RUN_DETAIL = TypeAdapter(RunDetail)


@router.post(
    "",
    status_code=status.HTTP_201_CREATED,
    response_model=RunCreated,
    dependencies=Mutating,
    responses={
        **BODY,
        422: E422,
        429: error("The queue is full"),
        503: E503,
    },
    summary="Start a run",
)
def create_run(body: RunCreate, manager: ManagerDep, store: StoreDep, response: Response) -> Any:
    """Queue a run from ``{"preset", "overrides"}`` or ``{"config"}``; it starts when it can.

    One ``realtime`` run runs at a time, plus up to ``max_parallel`` ``fast``
    runs (GET /api/health shows the limits).
    """
    config, prefix = resolve_config(body, store)
    try:
        run_id = manager.submit(config, preset=body.preset)
    except LimitExceeded as exc:
        unprocessable(exc, prefix, exc.field)
    response.headers["Location"] = f"/api/runs/{run_id}"
    return RunCreated(id=run_id, status=_record(store, run_id).status)


@router.get("", response_model=RunList, responses={422: E422}, summary="List runs")
def list_runs(
    store: StoreDep,
    manager: ManagerDep,
    status_: Annotated[
        RunStatus | None, Query(alias="status", description="Only runs with this status")
    ] = None,
    limit: Annotated[int, Query(ge=1, le=1000, description="Page size [-]")] = 100,
    offset: Annotated[int, Query(ge=0, le=_MAX_OFFSET, description="Runs to skip [-]")] = 0,
    study: Annotated[
        str | None,
        Query(pattern="^[0-9a-f]{32}$", description="Only the runs of this study (its id)"),
    ] = None,
) -> Any:
    """Runs, newest first, optionally filtered by status and by study."""
    since = _MODELS.mark()
    records = store.list_runs(status_, limit=limit, offset=offset, study_id=study)
    runs = [RunInfo.model_construct(**_info_fields(r, manager, since)) for r in records]
    return _json(_RUN_LIST, RunList.model_construct(runs=runs, offset=offset, limit=limit))


@router.get(
    "/{run_id}", response_model=RunDetail, responses={404: _E404}, summary="One run in full"
)
def get_run(run_id: RunId, store: StoreDep, manager: ManagerDep) -> Any:
    """Config, status, times, reason, summary, events, and the live state while running."""
    since = _MODELS.mark()
    found = store.run_with_events(run_id)
    if found is None:
        raise RunNotFound(f"unknown run id {run_id!r}")
    rec, events = found
    columns = list(rec.columns) if rec.columns is not None else None
    detail = RunDetail.model_construct(
        **_info_fields(rec, manager, since),
        columns=columns,
        units=column_units(columns or []),
        events=[_event(e) for e in events],
        live=_live(manager, run_id),
    )
    return _json(_RUN_DETAIL, detail)


@router.patch(
    "/{run_id}/params",
    response_model=ParamsAccepted,
    dependencies=Mutating,
    responses={**BODY, 404: _E404, 409: _E409, 422: E422},
    summary="Change a running run",
)
def patch_params(run_id: RunId, body: LiveParams, manager: ManagerDep) -> Any:
    """Validate a live change now; the run applies it at its next cycle and records an event.

    Changeable: gain, alpha, target, joint_ranges_deg, strict_limits (GET /api/health
    lists them as ``statuses.live_fields``). 409 when the run is not running.
    """
    changes = body.changes()
    if not changes:
        unprocessable(ValueError(f"give at least one of {', '.join(LIVE_FIELDS)}"), ["body"], "")
    try:
        config = manager.patch(run_id, changes)
    except ValidationError as exc:
        unprocessable(exc, ["body"])
    except ValueError as exc:
        unprocessable(exc, ["body"])
    return ParamsAccepted(id=run_id, changes=changes, config=config)


_STATE_CHANGE: dict[str, Any] = {
    "status_code": status.HTTP_202_ACCEPTED,
    "response_model": RunState,
    "dependencies": Mutating,
    "responses": {401: E401, 404: _E404, 409: _E409},
}
"""What stop, pause and resume have in common (they answer the stored status at once)."""


def _state(store: StoreDep, run_id: str, detail: str) -> RunState:
    return RunState(id=run_id, status=_record(store, run_id).status, detail=detail)


@router.post("/{run_id}/stop", **_STATE_CHANGE, summary="Stop a run")
def stop_run(run_id: RunId, manager: ManagerDep, store: StoreDep) -> Any:
    """A queued run ends ``stopped`` at once; a running one at its next control cycle."""
    manager.stop(run_id)
    state = _state(store, run_id, "stopped")
    if state.status is RunStatus.RUNNING:
        state.detail = "stops at the next control cycle"
    return state


@router.post("/{run_id}/pause", **_STATE_CHANGE, summary="Pause a running run")
def pause_run(run_id: RunId, manager: ManagerDep, store: StoreDep) -> Any:
    """The run holds still from its next cycle on (simulated time stops too).

    409 ``run_already_paused`` when it is paused already (no second ``pause`` event),
    409 ``run_not_running`` when it is queued or has ended.
    """
    manager.pause(run_id)
    return _state(store, run_id, "pauses at the next control cycle")


@router.post("/{run_id}/resume", **_STATE_CHANGE, summary="Resume a paused run")
def resume_run(run_id: RunId, manager: ManagerDep, store: StoreDep) -> Any:
    """The run goes on from its next cycle; 409 ``run_not_paused`` when it is not paused."""
    manager.resume(run_id)
    return _state(store, run_id, "resumes at the next control cycle")


def _rows_json(rows: np.ndarray) -> list[list[float | None]]:
    if np.isfinite(rows).all():
        out: list[list[float | None]] = rows.tolist()
        return out
    obj = rows.astype(object)
    obj[~np.isfinite(rows)] = None
    listed: list[list[float | None]] = obj.tolist()
    return listed


@router.get(
    "/{run_id}/samples",
    response_model=SamplesPage,
    responses={404: _E404, 422: E422},
    summary="A page of samples",
)
def get_samples(
    run_id: RunId,
    store: StoreDep,
    offset: Annotated[int, Query(ge=0, le=_MAX_OFFSET, description="Rows to skip [-]")] = 0,
    limit: Annotated[int, Query(ge=1, le=10_000, description="Most rows to return [-]")] = 1000,
) -> Any:
    """Rows in cycle order with the columns of the CSV export; NaN is null."""
    rec = _record(store, run_id)
    columns, rows = store.samples(run_id, offset=offset, limit=limit)
    page = {
        "columns": columns,
        "units": column_units(columns),
        "offset": offset,
        "total": rec.n_samples,
        "rows": _rows_json(rows),
    }
    body = json.dumps(page, allow_nan=False, separators=(",", ":"))
    return Response(body, media_type="application/json")


def _meta(store: RunStore, rec: RunRecord) -> dict[str, Any]:
    return run_meta(
        id=rec.id,
        preset=rec.preset,
        created_at=rec.created_at,
        started_at=rec.started_at,
        ended_at=rec.ended_at,
        config=rec.config,
        status=rec.status,
        reason=rec.reason,
        summary=rec.summary,
        events=store.events(rec.id),
    )


_EXPORT_TYPES = {
    "csv": "text/csv; charset=utf-8",
    "json": "application/json",
    "npz": "application/octet-stream",
}


@router.get(
    "/{run_id}/export",
    responses={
        200: {
            "description": "The file: CSV (header = column names, one row per cycle), JSON or NPZ",
            "content": {t: {} for t in _EXPORT_TYPES.values()},
        },
        404: _E404,
        409: _E409,
        422: E422,
    },
    summary="Download a run",
)
def export_run(
    run_id: RunId,
    store: StoreDep,
    settings: SettingsDep,
    format: Annotated[
        Literal["csv", "json", "npz"], Query(description="csv (streamed) | json | npz")
    ] = "csv",
) -> Response:
    """The samples as a download; the CSV has the same columns as ``pa10-servo run --out``."""
    rec = _record(store, run_id)
    if rec.columns is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT, detail=f"run {run_id} is {rec.status}: it has no samples"
        )
    name = f"pa10-servo-{run_id}.{format}"
    headers = {"Content-Disposition": f'attachment; filename="{name}"'}
    columns = list(rec.columns)
    if format == "csv":
        # at most MAX_CSV_STREAMS at once; a run deleted mid-stream (or an I/O error) aborts
        # the chunked body, so the client sees an incomplete download, never a short file
        if not _CSV_STREAMS.acquire(blocking=False):
            raise HTTPException(
                status.HTTP_429_TOO_MANY_REQUESTS,
                detail=f"{MAX_CSV_STREAMS} CSV exports are streaming; retry in a moment",
                headers={"Retry-After": "2"},
            )
        try:
            batches = store.iter_sample_batches(run_id)
        except BaseException:
            _CSV_STREAMS.release()
            raise
        chunks = iter_csv_chunks(columns, batches)
        timeout = settings.export_send_timeout_s
        return _streamed(chunks, _CSV_STREAMS, _EXPORT_TYPES["csv"], headers, timeout)
    # JSON and NPZ are streamed too: the rows present now go through a column-major
    # temporary file beside the database (memory: a batch and a chunk, whatever the run's
    # length); at most MAX_BUILT_EXPORTS at a time, as each one keeps a core busy
    if not _BUILT_EXPORTS.acquire(blocking=False):
        raise HTTPException(
            status.HTTP_429_TOO_MANY_REQUESTS,
            detail=f"{MAX_BUILT_EXPORTS} JSON/NPZ exports are being built; retry, or use csv",
            headers={"Retry-After": "2"},
        )
    try:
        meta = _meta(store, rec)
        batches = store.iter_sample_batches(run_id)
        write = iter_json_chunks if format == "json" else iter_npz_chunks
        chunks = write(meta, columns, rec.n_samples, batches, directory=store.path.parent)
    except BaseException:
        _BUILT_EXPORTS.release()
        raise
    return _streamed(
        chunks, _BUILT_EXPORTS, _EXPORT_TYPES[format], headers, settings.export_send_timeout_s
    )


@router.delete(
    "/{run_id}",
    status_code=status.HTTP_204_NO_CONTENT,
    dependencies=Mutating,
    responses={401: E401, 404: _E404, 409: _E409},
    summary="Delete a run",
)
def delete_run(run_id: RunId, manager: ManagerDep) -> Response:
    """Delete an ended run with its samples and events (409 while queued or running; a run
    just stopped, or whose end is being stored, is waited for, up to 30 s).

    Works on a full disk (the store keeps space in reserve for deletes). The store's
    forget hook takes the run's cached figures and models along once it is hidden."""
    manager.delete(run_id)
    return Response(status_code=status.HTTP_204_NO_CONTENT)


@router.get(
    "/{run_id}/camera.png",
    responses={
        200: {"description": "PNG of the hand image", "content": {"image/png": {}}},
        404: _E404,
        409: error("The run is not live or renders no image"),
    },
    summary="The live hand image",
)
def camera(run_id: RunId, manager: ManagerDep, store: StoreDep) -> Response:
    """Latest hand image of a running run, with the tracked point (green), the desired
    point (red) and the error (arrow, and e [px] in the text)."""
    rec = _record(store, run_id)
    config = manager.current_config(run_id)
    if config is None:
        raise HTTPException(
            status.HTTP_409_CONFLICT,
            detail=f"run {run_id} is {rec.status}: the hand image exists only while it runs",
        )
    snap = manager.image_snapshot(run_id)
    if snap is None:
        why = (
            "feature_source 'projection' renders no image"
            if config.feature_source == "projection"
            else "no image yet: the run is starting"
        )
        raise HTTPException(status.HTTP_409_CONFLICT, detail=f"run {run_id}: {why}")
    png = camera_png(snap, snap.features)
    return Response(png, media_type="image/png", headers={"Cache-Control": "no-store"})
