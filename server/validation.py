"""The one formatter of pydantic ValidationErrors, for the REST API, the CLI and the live view.

Each error becomes ``{"loc", "msg", "type"}`` with the field named (a whole-config check
whose message starts with ``"J0: ..."`` gets ``J0`` as its location) and with whatever
the client sent shortened to a short excerpt (`excerpt`): an error never echoes more than
a few dozen characters of input, however long the input was.
"""

from __future__ import annotations

import types
from collections.abc import Mapping, Sequence
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError
from pydantic.fields import FieldInfo

__all__ = [
    "MAX_LOC_CHARS",
    "MAX_MSG_CHARS",
    "error_lines",
    "excerpt",
    "issues",
    "named_field",
    "one_line",
    "request_issues",
    "without_union_tags",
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


def _unwrap(tp: Any) -> tuple[Any, str | None]:
    """``tp`` without ``Annotated``/``Optional``, and the union discriminator it declares."""
    tag: str | None = None
    while True:
        if get_origin(tp) is Annotated:
            base, *meta = get_args(tp)
            for m in meta:
                if isinstance(m, FieldInfo) and isinstance(m.discriminator, str):
                    tag = m.discriminator
            tp = base
        elif get_origin(tp) in (Union, types.UnionType):
            members = [a for a in get_args(tp) if a is not type(None)]
            if len(members) != 1:
                return tp, tag
            tp = members[0]
        else:
            return tp, tag


def _tagged_member(union: Any, discriminator: str, tag: object) -> type[BaseModel] | None:
    """The member of a discriminated ``union`` whose ``discriminator`` literal is ``tag``."""
    for member in get_args(union):
        member, _ = _unwrap(member)
        if not (isinstance(member, type) and issubclass(member, BaseModel)):
            continue
        field = member.model_fields.get(discriminator)
        literal = field is not None and get_origin(field.annotation) is Literal
        if literal and field is not None and tag in get_args(field.annotation):
            return member
    return None


def _model_field(model: type[BaseModel], name: object) -> FieldInfo | None:
    for key, field in model.model_fields.items():
        if name in (key, field.alias):
            return field
    return None


def without_union_tags(model: Any, loc: Sequence[str | int]) -> list[str | int]:
    """``loc`` (from validating ``model``) without the tags pydantic inserts for unions.

    pydantic names the member of a discriminated union it validated in the location
    (``target.schedule.sine.period_s``), a segment the client never typed: the location
    is walked through ``model``'s fields and a segment is dropped only where a field
    declares a discriminator and the segment is that union's tag, so a field or key that
    happens to be called like a tag stays.
    """
    out: list[str | int] = []
    tp, tag = _unwrap(model)
    for i, seg in enumerate(loc):
        if tag is not None:
            member = _tagged_member(tp, tag, seg)
            if member is None:
                return [*out, *loc[i:]]
            tp, tag = member, None  # the tag: not a segment the client typed
            continue
        out.append(seg)
        if isinstance(tp, type) and issubclass(tp, BaseModel):
            field = _model_field(tp, seg)
            if field is None:
                return [*out, *loc[i + 1 :]]
            tp, tag = _unwrap(field.annotation)
            if isinstance(field.discriminator, str):
                tag = field.discriminator
        elif get_origin(tp) in (list, tuple, set, frozenset, Sequence) and isinstance(seg, int):
            tp, tag = _unwrap((get_args(tp) or (Any,))[0])
        elif get_origin(tp) in (dict, Mapping):
            tp, tag = _unwrap((get_args(tp) or (Any, Any))[-1])
        else:
            return [*out, *loc[i + 1 :]]
    return out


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


def _validated_model(exc: ValidationError) -> Any:
    """The model a ValidationError came from, when known (it names it only by title)."""
    from server.sim.config import RunConfig

    return RunConfig if exc.title == RunConfig.__name__ else None


def issues(
    exc: ValidationError, prefix: Sequence[str | int] = (), model: Any = None
) -> list[dict[str, Any]]:
    """A ValidationError as ``[{"loc", "msg", "type"}]``, locations under ``prefix``.

    ``model`` is what was validated (default: RunConfig for a RunConfig error); union tags
    are dropped from the locations through it (`without_union_tags`).
    """
    model = model if model is not None else _validated_model(exc)
    out = []
    for err in exc.errors(include_url=False, include_context=False, include_input=False):
        raw = list(err["loc"])
        if model is not None:
            raw = without_union_tags(model, raw)
        loc = [*prefix, *(_loc_part(p) for p in raw)]
        out.append(_issue(loc, str(err["msg"]), str(err["type"])))
    return out


def request_issues(errors: Sequence[Any], body: Any = None) -> list[dict[str, Any]]:
    """FastAPI's request errors (``RequestValidationError.errors()``) in the same form.

    The echoed ``input`` and ``ctx`` are dropped (NaN/inf are not JSON; long input is not
    repeated back); a whole-config check gets the field its message names; under
    ``"body"``, union tags are dropped through ``body`` (the request's body model).
    """
    out = []
    for err in errors:
        raw = list(err.get("loc", ()))
        if body is not None and raw[:1] == ["body"]:
            raw = ["body", *without_union_tags(body, raw[1:])]
        loc = [_loc_part(p) for p in raw]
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
