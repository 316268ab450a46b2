"""The control cycle still makes the golden runs' numbers (tests/support/golden.py).

Every sample column and every summary field (but the wall-clock ones) of each golden
run must agree with the stored one to 1e-12 (relative and absolute): a speed-up of the
cycle, the core or the feature sources must change no exported number.
"""

from __future__ import annotations

import numpy as np
import pytest

from tests.support import golden


@pytest.fixture(scope="module", params=sorted(golden.CASES))
def case(request: pytest.FixtureRequest) -> tuple[str, tuple, tuple]:
    name = request.param
    return name, golden.run(name), golden.load(name)


def test_the_golden_data_are_small() -> None:
    total = sum(p.stat().st_size for p in golden.GOLDEN_DIR.iterdir())
    assert total < 1_000_000


def test_every_sample_column_matches_the_golden_run(case) -> None:
    name, (columns, rows, _), (want_columns, want_rows, _) = case
    assert columns == want_columns
    assert rows.shape == want_rows.shape, name
    close = np.isclose(rows, want_rows, rtol=golden.RTOL, atol=golden.ATOL, equal_nan=True)
    if not close.all():
        bad_rows, bad_cols = np.nonzero(~close)
        first = [
            f"row {r} {columns[c]}: {rows[r, c]!r} != {want_rows[r, c]!r}"
            for r, c in zip(bad_rows[:10], bad_cols[:10], strict=True)
        ]
        cols = sorted({columns[c] for c in bad_cols})
        pytest.fail(
            f"{name}: {close.size - close.sum()} values differ in {cols}:\n" + "\n".join(first)
        )


def test_the_summary_matches_the_golden_run(case) -> None:
    name, (_, _, summary), (_, _, want) = case
    diffs = golden.differences(summary, want)
    assert not diffs, f"{name}:\n" + "\n".join(diffs[:20])


def test_the_comparison_sees_a_change_at_the_tolerance() -> None:
    want = {"a": [1.0, 2.0], "b": {"c": 3.0}, "s": "x"}
    assert not golden.differences({"a": [1.0, 2.0 + 1e-13], "b": {"c": 3.0}, "s": "x"}, want)
    assert golden.differences({"a": [1.0, 2.0 + 1e-10], "b": {"c": 3.0}, "s": "x"}, want)
    assert golden.differences({"a": [1.0, 2.0], "b": {"c": 3.0}, "s": "y"}, want)
    assert golden.differences({"a": [1.0], "b": {"c": 3.0}, "s": "x"}, want)
