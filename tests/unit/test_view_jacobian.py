"""Ĵ against J as an m × n table: labels, entries, shading, the relative error, its rate."""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from server.view.jacobian import (
    JacobianPanel,
    format_entry,
    jacobian_table,
    relative_error,
)

POSE = ("c0.u", "c0.v", "c1.u", "c1.v", "c2.u", "c2.v")
ARM7 = (1, 2, 3, 4, 5, 6, 7)


def test_relative_error_is_the_ratio_of_frobenius_norms() -> None:
    j = np.array([[3.0, 0.0], [0.0, 4.0]])
    assert relative_error(j, j) == 0.0
    assert relative_error(j * 1.1, j) == pytest.approx(0.1)
    assert math.isnan(relative_error(np.full((2, 2), np.nan), j))
    assert math.isnan(relative_error(j, np.zeros((2, 2))))
    assert math.isnan(relative_error(np.zeros((1, 2)), j))


def test_entries_stay_short() -> None:
    assert format_entry(-0.123) == "-0.12"
    assert format_entry(12.34) == "12.3"
    assert format_entry(-123.4) == "-123"
    assert format_entry(-0.001) == "0.00"
    assert format_entry(float("nan")) == "–"
    for v in (1e5, -3.3e7, 9999.9, -9.999):
        assert len(format_entry(v)) <= 6


def test_a_6_by_7_table_has_every_label_and_entry() -> None:
    rng = np.random.default_rng(1)
    jtrue = rng.normal(size=(6, 7))
    jhat = jtrue + 0.1
    text = jacobian_table(POSE, ARM7, jhat, jtrue, t_s=2.5)
    assert "(6 × 7)" in text and "t = 2.5 s" in text
    assert f"{relative_error(jhat, jtrue):.3f}" in text
    head = re.findall(r"<th[^>]*>([^<]*)</th>", text)
    assert head == ["", "S1", "S2", "S3", "E1", "E2", "W1", "W2", *POSE]
    assert text.count("<tr>") == 7  # the header and one row per feature
    assert text.count("<td ") == 42
    assert format_entry(jhat[3, 4]) in text and format_entry(jtrue[3, 4]) in text
    assert "\n\n" not in text.split("\n\n", 1)[1]  # one HTML block: no blank line inside


def test_cells_are_shaded_by_their_error() -> None:
    jtrue = np.array([[1.0, -2.0]])
    same = jacobian_table(("v",), (2, 6), jtrue, jtrue)
    off = jacobian_table(("v",), (2, 6), np.array([[1.0, 0.0]]), jtrue)
    shades = re.findall(r"background:(#[0-9a-f]{6})", off)
    assert re.findall(r"background:(#[0-9a-f]{6})", same) == ["#ffffff", "#ffffff"]
    assert shades[0] == "#ffffff" and shades[1] != "#ffffff"


def test_a_shape_that_does_not_fit_shows_nothing_and_labels_are_escaped() -> None:
    assert "no run" in jacobian_table(("v",), (2, 6), np.zeros((2, 2)), np.zeros((1, 2)))
    text = jacobian_table(("<b>x</b>",), (2,), np.ones((1, 1)), np.ones((1, 1)))
    assert "<b>x</b>" not in text and "&lt;b&gt;" in text


class _Markdown:
    def __init__(self, content: str) -> None:
        self.content = content
        self.assigned = 0

    def __setattr__(self, name: str, value: object) -> None:
        if name == "content" and hasattr(self, "assigned"):
            object.__setattr__(self, "assigned", self.assigned + 1)
        object.__setattr__(self, name, value)

    def remove(self) -> None:
        pass


class _Gui:
    def add_markdown(self, content: str, order: float | None = None) -> _Markdown:
        return _Markdown(content)


def test_the_panel_sends_at_most_its_rate_and_only_changes() -> None:
    panel = JacobianPanel(_Gui(), hz=2.0)  # type: ignore[arg-type]
    j = np.ones((1, 2))
    assert panel.show(("v",), (2, 6), j, j, now=0.0)
    assert not panel.show(("v",), (2, 6), 2 * j, j, now=0.2)  # too soon
    assert not panel.show(("v",), (2, 6), j, j, now=0.6)  # due, but the same text
    assert panel.show(("v",), (2, 6), 2 * j, j, now=1.2)
    assert panel.sent == 2 and panel.handle.assigned == 2
    panel.clear()
    assert "no run" in panel.text
