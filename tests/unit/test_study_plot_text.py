"""A study's figures draw the names a client gave (the study's name, a swept value) as
plain text: matplotlib would parse a pair of dollar signs as mathtext and fail the
figure on a name like ``cost $\\foo$`` (an unknown symbol)."""

from __future__ import annotations

from typing import Literal

import pytest

from server.studies.plots import PlotRequest, render_plot
from server.studies.table import Column, StudyTable

TABLE = StudyTable(
    columns=[
        Column("gain", "-", "parameter"),
        Column("note", "-", "parameter"),
        Column("final_error_px", "px", "metric"),
    ],
    rows=[[0.05, "a $\\foo$ b", 0.1], [0.1, "plain", 0.2], [0.05, "plain", 0.3]],
)

PNG = b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("name", ["heatmap", "lines"])
def test_a_title_with_dollar_signs_is_drawn_as_it_reads(name: Literal["heatmap", "lines"]) -> None:
    req = PlotRequest(
        name=name,
        metric="final_error_px",
        x="gain",
        y="note",
        title="cost $\\foo$ $x^{$: final_error_px",
        width_px=480,
        height_px=320,
    )
    assert render_plot(TABLE, req).startswith(PNG)
