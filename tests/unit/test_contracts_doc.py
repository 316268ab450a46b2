"""docs/CONTRACTS.md names every field of `Snapshot` and `RunSummary` once, as the code has them."""

from __future__ import annotations

import dataclasses
import itertools
import re
from pathlib import Path

from server.sim.summary import JointRangeUse, RunSummary
from server.sim.types import Snapshot

DOC = Path(__file__).resolve().parents[2] / "docs" / "CONTRACTS.md"


def _section(start: str, end: str) -> str:
    text = DOC.read_text(encoding="utf-8")
    i = text.index(start)
    return text[i : text.index(end, i)]


def _names(text: str) -> list[str]:
    """Every `code` name in ``text``, with ``a_{x,y}`` expanded to ``a_x``, ``a_y``."""
    out: list[str] = []
    for token in re.findall(r"`([^`]+)`", text):
        parts = re.split(r"\{([^}]*)\}", token)
        choices = [[p] if i % 2 == 0 else p.split(",") for i, p in enumerate(parts)]
        out += ["".join(c).strip() for c in itertools.product(*choices)]
    return out


def _first_column(text: str) -> list[str]:
    """The names in the first cell of each table row of ``text``."""
    rows = [line.strip() for line in text.splitlines() if line.strip().startswith("| `")]
    return [name for row in rows for name in _names(row.split("|")[1])]


def test_every_snapshot_field_is_in_the_contract_once() -> None:
    table = _first_column(_section("- `Snapshot` (frozen", "- `RunResult`"))
    fields = [f.name for f in dataclasses.fields(Snapshot)]
    assert sorted(table) == sorted(fields), (
        f"missing {set(fields) - set(table)}, unknown {set(table) - set(fields)}"
    )
    assert len(table) == len(set(table)), "a Snapshot field is listed twice"


def test_every_summary_field_is_in_the_contract_once() -> None:
    section = _section("### `RunSummary`", "### The exported run document")
    table = _first_column(section)
    fields = list(RunSummary.model_fields)
    assert sorted(table) == sorted(fields), (
        f"missing {set(fields) - set(table)}, unknown {set(table) - set(fields)}"
    )
    assert len(table) == len(set(table)), "a summary field is listed twice"
    named = set(_names(section))
    assert set(JointRangeUse.model_fields) <= named
