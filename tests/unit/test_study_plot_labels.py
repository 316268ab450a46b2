"""The legend of a study's line plot gives each line's value with its unit."""

from __future__ import annotations

from server.studies.plots import line_label
from server.studies.table import Column, StudyTable

TABLE = StudyTable(
    columns=[
        Column("alpha.1", "deg²", "parameter"),
        Column("gain", "-", "parameter"),
        Column("J0.0.1", "px/deg", "parameter"),
        Column("final_error_px", "px", "metric"),
    ],
    rows=[[2e-5, 0.05, -1.0, 0.1]],
)


def test_a_line_is_named_with_its_value_and_unit() -> None:
    assert line_label(TABLE, "alpha.1", 2e-5) == "alpha.1 = 2e-05 deg²"
    assert line_label(TABLE, "J0.0.1", -1.0) == "J0.0.1 = -1 px/deg"


def test_a_dimensionless_value_carries_no_unit() -> None:
    assert line_label(TABLE, "gain", 0.05) == "gain = 0.05"
