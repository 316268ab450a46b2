"""The one formatter of pydantic ValidationErrors, for the REST API, the CLI and the live view.

Each error becomes ``{"loc", "msg", "type"}`` with the field named (a whole-config check
whose message starts with ``"J0: ..."`` gets ``J0`` as its location) and with whatever
the client sent shortened to a short excerpt (`excerpt`): an error never echoes more than
a few dozen characters of input, however long the input was.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from pydantic import ValidationError

__all__ = [
    "MAX_LOC_CHARS",
    "MAX_MSG_CHARS",
    "error_lines",
    "excerpt",
    "issues",
    "named_field",
    "one_line",
    "request_issues",
]

MAX_LOC_CHARS = 64
"""Longest location part (e.g. an unknown key a client sent) in an error [characters]."""
MAX_MSG_CHARS = 240
"""Longest error message [characters]; longer ones (echoing input) are cut."""


def excerpt(value: object, limit: int = MAX_MSG_CHARS) -> str:
    """``str(value)``, cut to ``limit`` characters with an ellipsis when longer."""
    text = str(value)
    return text if len(text) <= limit else text[: max(0, limit - 1)] + "…"


def _loc_part(part: Any) -> str | int:
    return (
        part
        if isinstance(part, int) and not isinstance(part, bool)
        else excerpt(part, MAX_LOC_CHARS)
    )


def named_field(msg: str) -> str | None:
    """The RunConfig field a message like ``"Value error, J0: expected ..."`` is about."""
    from server.sim.config import RunConfig

    text = msg.removeprefix("Value error, ")
    head = text.split(":", 1)[0].strip() if ":" in text else ""
    return head if head in RunConfig.model_fields else None


def _issue(loc: list[str | int], msg: str, kind: str) -> dict[str, Any]:
    if not loc or loc[-1] in ("config", "body", "overrides"):
        named = named_field(msg)
        if named and (not loc or loc[-1] != named):
            loc = [*loc, named]
    return {"loc": loc, "msg": excerpt(msg), "type": excerpt(kind, MAX_LOC_CHARS)}


def issues(exc: ValidationError, prefix: Sequence[str | int] = ()) -> list[dict[str, Any]]:
    """A ValidationError as ``[{"loc", "msg", "type"}]``, locations under ``prefix``."""
    out = []
    for err in exc.errors(include_url=False, include_context=False, include_input=False):
        loc = [*prefix, *(_loc_part(p) for p in err["loc"])]
        out.append(_issue(loc, str(err["msg"]), str(err["type"])))
    return out


def request_issues(errors: Sequence[Any]) -> list[dict[str, Any]]:
    """FastAPI's request errors (``RequestValidationError.errors()``) in the same form.

    The echoed ``input`` and ``ctx`` are dropped (NaN/inf are not JSON; long input is not
    repeated back); a whole-config check gets the field its message names.
    """
    out = []
    for err in errors:
        loc = [_loc_part(p) for p in err.get("loc", ())]
        out.append(_issue(loc, str(err.get("msg", "")), str(err.get("type", "value_error"))))
    return out


def error_lines(exc: ValidationError, prefix: Sequence[str | int] = ()) -> list[str]:
    """One ``"loc: msg"`` line per error (``config`` when the location is empty)."""
    return [
        f"{'.'.join(str(p) for p in item['loc']) or 'config'}: {item['msg']}"
        for item in issues(exc, prefix)
    ]


def one_line(exc: ValidationError) -> str:
    """Every error on one line, ``"loc: msg; loc: msg"`` (for the live view's messages)."""
    return "; ".join(error_lines(exc))
