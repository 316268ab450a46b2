"""The shipped example studies validate, and their figures name swept fields and metrics."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from server.studies.spec import StudySpec, expand
from server.studies.table import PER_JOINT_METRICS, RANGE_METRICS, SCALAR_METRICS

EXAMPLES = Path(__file__).resolve().parents[2] / "examples" / "studies"
SPECS = sorted(EXAMPLES.glob("*.json"))


def test_there_are_three_examples() -> None:
    assert [p.stem for p in SPECS] == ["alpha2_x_gain", "j0_case1_vs_case2", "noise_x_rho"]
    assert (EXAMPLES / "drive_study.py").is_file()


@pytest.mark.parametrize("path", SPECS, ids=[p.stem for p in SPECS])
def test_an_example_expands_and_its_figures_fit(path: Path) -> None:
    spec = StudySpec.model_validate(json.loads(path.read_text(encoding="utf-8")))
    points = expand(spec)
    assert 1 <= len(points) <= 50  # small enough for a laptop in minutes
    swept = spec.swept()
    for fig in spec.figures:
        assert fig.x in swept and (fig.y is None or fig.y in swept)
        head, _, tail = fig.metric.partition(".")
        assert (
            fig.metric in SCALAR_METRICS
            or head in PER_JOINT_METRICS
            or (head == "joint_ranges" and tail.split(".")[-1] in RANGE_METRICS)
        ), fig.metric
