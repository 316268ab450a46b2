"""The one ValidationError formatter: fields named, client input never echoed at length."""

from __future__ import annotations

import pytest
from pydantic import ValidationError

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
