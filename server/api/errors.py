"""Exception → HTTP status mapping: 404 unknown id, 409 wrong state, 422 field, 429 queue full."""

from __future__ import annotations

import sqlite3
from collections.abc import Sequence
from typing import Any, NoReturn

from fastapi import FastAPI, HTTPException, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from server.manager import LimitExceeded, ManagerClosed, QueueFull, RunStateError
from server.sim.types import RunStatus
from server.store import RunNotFound, StoreError, StoreFullError, StudyStatus
from server.studies.service import StudyNotFound, StudyStateError
from server.validation import excerpt, issues, named_field, request_issues

__all__ = ["field_errors", "install_error_handlers", "request_errors", "unprocessable"]

MAX_DETAIL_CHARS = 300
"""Longest ``detail`` message of a 4xx/5xx [characters] (messages may quote client input)."""

field_errors = issues
"""pydantic errors as FastAPI's ``[{"loc", "msg", "type"}]`` (see `server.validation`)."""
request_errors = request_issues
"""FastAPI's request errors without the echoed input, fields named (`server.validation`)."""


def unprocessable(
    exc: Exception, prefix: Sequence[str | int], field: str | None = None
) -> NoReturn:
    """Raise a 422 naming the field for a ValidationError / ValueError / KeyError."""
    if isinstance(exc, ValidationError):
        detail = field_errors(exc, prefix)
    else:
        msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        loc = [*prefix, field] if field else list(prefix)
        named = named_field(msg) if field is None else None
        if named:
            loc = [*prefix, named]
        detail = [{"loc": loc, "msg": excerpt(msg), "type": "value_error"}]
    raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=detail)


def _message(status_code: int, exc: Exception, headers: dict[str, str] | None = None) -> Any:
    """``{"detail"}``, plus ``"problem"`` (and the run's ``"status"``) for state conflicts."""
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    body: dict[str, Any] = {"detail": excerpt(text, MAX_DETAIL_CHARS)}
    problem = getattr(exc, "problem", None)
    if isinstance(exc, StudyNotFound):
        problem = "study_not_found"
    elif isinstance(exc, RunNotFound):
        problem = "run_not_found"
    if problem is not None:
        body["problem"] = problem
    run_status = getattr(exc, "status", None)
    if isinstance(run_status, RunStatus | StudyStatus):
        body["status"] = run_status.value
    return JSONResponse(body, status_code=status_code, headers=headers)


def _body_model(request: Request) -> Any:
    """The body model of the route a request matched (None without one)."""
    field = getattr(request.scope.get("route"), "body_field", None)
    info = getattr(field, "field_info", None)
    return getattr(info, "annotation", None)


def install_error_handlers(app: FastAPI) -> None:
    """Map the manager's and store's exceptions to status codes with a ``detail`` message."""

    async def not_found(request: Request, exc: Exception) -> Any:
        return _message(status.HTTP_404_NOT_FOUND, exc)

    async def conflict(request: Request, exc: Exception) -> Any:
        return _message(status.HTTP_409_CONFLICT, exc)

    async def too_many(request: Request, exc: Exception) -> Any:
        return _message(status.HTTP_429_TOO_MANY_REQUESTS, exc, {"Retry-After": "5"})

    async def closed(request: Request, exc: Exception) -> Any:
        return _message(status.HTTP_503_SERVICE_UNAVAILABLE, exc)

    async def full(request: Request, exc: Exception) -> Any:
        body: dict[str, Any] = {"detail": excerpt(str(exc), 600)}
        if isinstance(exc, StoreFullError):
            body |= {"free_bytes": exc.free_bytes, "needed_bytes": exc.needed_bytes}
        return JSONResponse(body, status_code=status.HTTP_507_INSUFFICIENT_STORAGE)

    async def limit(request: Request, exc: Exception) -> Any:
        field = exc.field if isinstance(exc, LimitExceeded) else "body"
        detail = [{"loc": ["body", field], "msg": str(exc), "type": "limit_exceeded"}]
        return JSONResponse({"detail": detail}, status_code=422)

    async def invalid_request(request: Request, exc: Exception) -> Any:
        errors = exc.errors() if isinstance(exc, RequestValidationError) else []
        return JSONResponse({"detail": request_errors(errors, _body_model(request))}, 422)

    async def internal(request: Request, exc: Exception) -> Any:
        # the exception itself goes to the server log (Starlette re-raises it after this)
        if isinstance(exc, StoreError | sqlite3.Error | OSError):
            detail = f"storage error ({type(exc).__name__}); the server log has the details"
            return JSONResponse({"detail": detail}, status_code=503, headers={"Retry-After": "5"})
        detail = f"internal error ({type(exc).__name__}); the server log has the details"
        return JSONResponse({"detail": detail}, status_code=500)

    app.add_exception_handler(Exception, internal)
    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(RunNotFound, not_found)
    app.add_exception_handler(RunStateError, conflict)
    app.add_exception_handler(StudyStateError, conflict)
    app.add_exception_handler(QueueFull, too_many)
    app.add_exception_handler(ManagerClosed, closed)
    app.add_exception_handler(StoreFullError, full)
    app.add_exception_handler(LimitExceeded, limit)
