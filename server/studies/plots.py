"""Figures of a study's table: a heat map of a metric over two swept fields, lines over one.

Values of a field are shown as categories in the order they first appear (numbers sorted),
so lists such as α = [0, 2e-5, 1] work as well as numbers; the runs that share a cell
(repeats, other swept fields) are combined by ``agg`` (mean by default). Drawn with
matplotlib's object API (no pyplot), safe in any thread or figure process.
"""

from __future__ import annotations

import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from server.studies.table import StudyTable

__all__ = ["AGGREGATES", "FIGURE_NAMES", "PlotError", "PlotRequest", "render_plot"]

FIGURE_NAMES = ("heatmap", "lines")
AGGREGATES = ("mean", "median", "min", "max")
Aggregate = Literal["mean", "median", "min", "max"]


class PlotError(ValueError):
    """The figure cannot be drawn from these arguments; ``field`` names the bad one."""

    def __init__(self, field: str, message: str) -> None:
        super().__init__(message)
        self.field = field


@dataclass(frozen=True)
class PlotRequest:
    """What to draw: ``name`` (heatmap | lines), the metric and the swept fields."""

    name: Literal["heatmap", "lines"]
    metric: str
    x: str
    y: str | None = None  #: heatmap: the second field; lines: one line per its value
    agg: Aggregate = "mean"
    width_px: int = 960
    height_px: int = 600
    title: str | None = None


def _key(value: Any) -> str:
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def plain_text(text: str) -> str:
    """``text`` drawn by matplotlib as it reads: its dollar signs escaped, since a pair of
    them would start mathtext (a study's name such as ``cost $\\foo$`` failed the figure:
    an unknown symbol)."""
    return text.replace("$", r"\$")


def _label(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.4g}"
    if isinstance(value, list):
        return "[" + ", ".join(_label(v) for v in value) + "]"
    return plain_text(str(value))


def _categories(values: Sequence[Any]) -> list[Any]:
    """Distinct values, numbers sorted, others in order of appearance."""
    seen: dict[str, Any] = {}
    for v in values:
        seen.setdefault(_key(v), v)
    distinct = list(seen.values())
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in distinct):
        distinct.sort()
    return distinct


def _combine(values: list[float], agg: Aggregate) -> float:
    finite = [v for v in values if v is not None and math.isfinite(v)]
    if not finite:
        return math.nan
    arr = np.asarray(finite, dtype=np.float64)
    if agg == "median":
        return float(np.median(arr))
    if agg == "min":
        return float(arr.min())
    if agg == "max":
        return float(arr.max())
    return float(arr.mean())


def check(table: StudyTable, req: PlotRequest) -> None:
    """Raise PlotError naming the query field that does not fit the table."""
    params, metrics = table.parameters, table.metrics
    if req.metric not in metrics:
        raise PlotError("metric", f"unknown metric {req.metric!r}: use one of {', '.join(metrics)}")
    if req.x not in params:
        known = ", ".join(params) or "none"
        raise PlotError("x", f"{req.x!r} is not a swept field of this study (swept: {known})")
    if req.y is not None and req.y not in params:
        raise PlotError("y", f"{req.y!r} is not a swept field of this study")
    if req.name == "heatmap" and (req.y is None or req.y == req.x):
        raise PlotError("y", "a heat map needs a second swept field y, other than x")


def _unit(table: StudyTable, name: str) -> str:
    col = next(c for c in table.columns if c.name == name)
    return col.header


def line_label(table: StudyTable, field: str, value: Any) -> str:
    """The legend entry of one line: ``alpha.1 = 2e-05 deg²`` (no unit for ``-``)."""
    unit = next(c.unit for c in table.columns if c.name == field)
    return f"{field} = {_label(value)}" + (f" {unit}" if unit not in ("", "-") else "")


def render_plot(table: StudyTable, req: PlotRequest) -> bytes:
    """The PNG of ``req`` over ``table``; PlotError if the request does not fit it."""
    check(table, req)
    xs = table.column(req.x)
    ys = table.column(req.y) if req.y is not None else [None] * len(xs)
    ms = table.column(req.metric)
    fig = Figure(figsize=(req.width_px / 100, req.height_px / 100), dpi=100, layout="constrained")
    FigureCanvasAgg(fig)
    ax = fig.add_subplot()
    metric_header = _unit(table, req.metric)
    x_cats = _categories(xs)
    if req.name == "heatmap":
        assert req.y is not None
        y_cats = _categories(ys)
        cells: dict[tuple[str, str], list[float]] = {}
        for x, y, m in zip(xs, ys, ms, strict=True):
            cells.setdefault((_key(x), _key(y)), []).append(m)
        grid = np.full((len(y_cats), len(x_cats)), np.nan)
        for i, y in enumerate(y_cats):
            for j, x in enumerate(x_cats):
                grid[i, j] = _combine(cells.get((_key(x), _key(y)), []), req.agg)
        masked = np.ma.masked_invalid(grid)
        cmap = colormaps["viridis"].with_extremes(bad="#dddddd")
        image = ax.imshow(masked, origin="lower", aspect="auto", cmap=cmap)
        fig.colorbar(image, ax=ax, label=f"{metric_header} ({req.agg})")
        finite = grid[np.isfinite(grid)]
        mid = float(np.mean([finite.min(), finite.max()])) if finite.size else 0.0
        for i in range(grid.shape[0]):
            for j in range(grid.shape[1]):
                v = grid[i, j]
                text = "n/a" if not math.isfinite(v) else f"{v:.3g}"
                color = "black" if not math.isfinite(v) or v > mid else "white"
                ax.text(j, i, text, ha="center", va="center", fontsize=9, color=color)
        ax.set_xticks(range(len(x_cats)), [_label(v) for v in x_cats], rotation=30, ha="right")
        ax.set_yticks(range(len(y_cats)), [_label(v) for v in y_cats])
        ax.set_ylabel(_unit(table, req.y))
    else:
        numeric = all(isinstance(v, int | float) and not isinstance(v, bool) for v in x_cats)
        positions = {_key(v): (float(v) if numeric else float(i)) for i, v in enumerate(x_cats)}
        groups = _categories(ys) if req.y is not None else [None]
        for g in groups:
            sel = [(x, m) for x, y, m in zip(xs, ys, ms, strict=True) if _key(y) == _key(g)]
            pos = [positions[_key(v)] for v in x_cats]
            line = [_combine([m for x, m in sel if _key(x) == _key(v)], req.agg) for v in x_cats]
            label = line_label(table, req.y, g) if req.y is not None else req.agg
            (drawn,) = ax.plot(pos, line, marker="o", label=label)
            pts = [(positions[_key(x)], m) for x, m in sel if m is not None]
            if pts:
                px, py = zip(*pts, strict=True)
                ax.scatter(px, py, s=12, alpha=0.35, color=drawn.get_color())
        if not numeric:
            ax.set_xticks(
                [positions[_key(v)] for v in x_cats],
                [_label(v) for v in x_cats],
                rotation=30,
                ha="right",
            )
        ax.set_ylabel(f"{metric_header} ({req.agg}; dots: runs)")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    ax.set_xlabel(_unit(table, req.x))
    ax.set_title(
        plain_text(req.title or f"{req.metric} over {req.x}" + (f" × {req.y}" if req.y else ""))
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    return buf.getvalue()


def default_request(table: StudyTable, name: str) -> dict[str, str | None]:
    """Sensible defaults: the first metric and the first (two) swept fields."""
    params = table.parameters
    metric = "final_error_px" if "final_error_px" in table.metrics else table.metrics[0]
    return {
        "metric": metric,
        "x": params[0] if params else None,
        "y": params[1] if len(params) > 1 else None,
    }
