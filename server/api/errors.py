"""Exception → HTTP status mapping: 404 unknown id, 409 wrong state, 422 field, 429 queue full."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, NoReturn

from fastapi import FastAPI, HTTPException, Request, status
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import ValidationError

from server.manager import LimitExceeded, ManagerClosed, QueueFull, RunStateError
from server.sim.config import RunConfig
from server.store import RunNotFound, StoreFullError

__all__ = ["field_errors", "install_error_handlers", "request_errors", "unprocessable"]


def field_errors(exc: ValidationError, prefix: Sequence[str | int]) -> list[dict[str, Any]]:
    """pydantic errors as FastAPI's ``[{"loc", "msg", "type"}]``, locations under ``prefix``."""
    out = []
    for err in exc.errors(include_url=False, include_context=False, include_input=False):
        loc = [*prefix, *err["loc"]]
        if not err["loc"]:  # a whole-model check: its message starts with "field: ..."
            named = _named_field(err["msg"])
            loc += [named] if named else []
        out.append({"loc": loc, "msg": err["msg"], "type": err["type"]})
    return out


def request_errors(errors: Sequence[Any]) -> list[dict[str, Any]]:
    """FastAPI's request errors without the echoed input (NaN/inf are not JSON), fields named.

    A whole-config check (``loc`` ending at ``config``) gets the field its message names.
    """
    out = []
    for err in errors:
        loc = list(err.get("loc", ()))
        msg = str(err.get("msg", ""))
        named = _named_field(msg)
        if named and (not loc or loc[-1] in ("config", "body")):
            loc.append(named)
        out.append({"loc": loc, "msg": msg, "type": err.get("type", "value_error")})
    return out


def _named_field(msg: str) -> str | None:
    """The RunConfig field a message like "Value error, J0: expected ..." is about."""
    text = msg.removeprefix("Value error, ")
    head = text.split(":", 1)[0].strip() if ":" in text else ""
    return head if head in RunConfig.model_fields else None


def unprocessable(
    exc: Exception, prefix: Sequence[str | int], field: str | None = None
) -> NoReturn:
    """Raise a 422 naming the field for a ValidationError / ValueError / KeyError."""
    if isinstance(exc, ValidationError):
        detail = field_errors(exc, prefix)
    else:
        msg = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
        loc = [*prefix, field] if field else list(prefix)
        named = _named_field(msg) if field is None else None
        if named:
            loc = [*prefix, named]
        detail = [{"loc": loc, "msg": msg, "type": "value_error"}]
    raise HTTPException(status.HTTP_422_UNPROCESSABLE_CONTENT, detail=detail)


def _message(status_code: int, exc: Exception, headers: dict[str, str] | None = None) -> Any:
    text = str(exc.args[0]) if isinstance(exc, KeyError) and exc.args else str(exc)
    return JSONResponse({"detail": text}, status_code=status_code, headers=headers)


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
        return _message(status.HTTP_507_INSUFFICIENT_STORAGE, exc)

    async def limit(request: Request, exc: Exception) -> Any:
        field = exc.field if isinstance(exc, LimitExceeded) else "body"
        detail = [{"loc": ["body", field], "msg": str(exc), "type": "limit_exceeded"}]
        return JSONResponse({"detail": detail}, status_code=422)

    async def invalid_request(request: Request, exc: Exception) -> Any:
        errors = exc.errors() if isinstance(exc, RequestValidationError) else []
        return JSONResponse({"detail": request_errors(errors)}, status_code=422)

    app.add_exception_handler(RequestValidationError, invalid_request)
    app.add_exception_handler(RunNotFound, not_found)
    app.add_exception_handler(RunStateError, conflict)
    app.add_exception_handler(QueueFull, too_many)
    app.add_exception_handler(ManagerClosed, closed)
    app.add_exception_handler(StoreFullError, full)
    app.add_exception_handler(LimitExceeded, limit)
