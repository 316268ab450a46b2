"""The one ValidationError formatter: fields named, client input never echoed at length."""

from __future__ import annotations

from typing import Annotated, Literal

import pytest
from pydantic import BaseModel, Field, ValidationError

from server.sim.config import RunConfig, preset
from server.validation import MAX_MSG_CHARS, error_lines, excerpt, issues, one_line


def _error(**overrides: object) -> ValidationError:
    with pytest.raises(ValidationError) as info:
        preset("case3", overrides)
    return info.value


def test_fields_are_named_and_whole_config_checks_get_their_field() -> None:
    assert ["gain"] in [i["loc"] for i in issues(_error(gain=5.0))]
    whole = issues(_error(J0=[[1.0]]), ["body", "config"])
    assert ["body", "config", "J0"] in [i["loc"] for i in whole]


def test_long_input_is_cut_to_an_excerpt() -> None:
    big = "x" * 100_000
    with pytest.raises(ValidationError) as info:
        RunConfig.model_validate({big: 1})
    (item,) = issues(info.value)
    assert len(str(item["loc"])) < 100 and len(item["msg"]) <= MAX_MSG_CHARS
    assert len(excerpt(big)) == MAX_MSG_CHARS and excerpt("short") == "short"


def test_the_cli_and_the_view_use_the_same_lines() -> None:
    exc = _error(gain=5.0, seed="1")
    assert one_line(exc) == "; ".join(error_lines(exc))
    assert any(line.startswith("gain: ") for line in error_lines(exc))


class _Wave(BaseModel):
    kind: Literal["sine"] = "sine"
    sine: int  # a field called like the tag


class _Flat(BaseModel):
    kind: Literal["flat"] = "flat"


class _Outer(BaseModel):
    shape: Annotated[_Wave | _Flat, Field(discriminator="kind")]
    waves: list[Annotated[_Wave | _Flat, Field(discriminator="kind")]] = []
    named: dict[str, int] = {}


def test_union_tags_leave_the_location_and_fields_called_like_them_stay() -> None:
    with pytest.raises(ValidationError) as info:
        RunConfig.model_validate(
            {"target": {"schedule": {"kind": "sine", "amplitude_px": [1.0], "period_s": 0}}}
        )
    assert [i["loc"] for i in issues(info.value, ["body"])] == [
        ["body", "target", "schedule", "period_s"]
    ]
    assert error_lines(info.value)[0].startswith("target.schedule.period_s: ")
    with pytest.raises(ValidationError) as info:
        _Outer.model_validate(
            {
                "shape": {"kind": "sine", "sine": "x"},
                "waves": [{"kind": "sine", "sine": "y"}],
                "named": {"sine": "z"},
            }
        )
    raw = sorted(tuple(e["loc"]) for e in info.value.errors())
    assert ("shape", "sine", "sine") in raw and ("named", "sine") in raw
    assert sorted(tuple(i["loc"]) for i in issues(info.value, model=_Outer)) == [
        ("named", "sine"),
        ("shape", "sine"),
        ("waves", 0, "sine"),
    ]
