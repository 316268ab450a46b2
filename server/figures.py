"""PNG figures of runs (joint angles, image error, Ĵ vs true, motion share and torque) drawn
with matplotlib's Agg, sized by the runs' features m × active joints n.

Everything is computed from what :class:`server.store.RunStore` keeps for a run:
its sample ``columns`` (see :func:`server.sim.columns.sample_columns`), ``rows``
(N, C) and ``config`` (the stored JSON dict, or a :class:`RunConfig`). Only the
object-oriented API is used (a fresh :class:`~matplotlib.figure.Figure` per call,
never ``pyplot``), and drawing is serialised by a lock, so the functions are safe
to call from the server's worker threads.

Drawn for speed (a 6 × 7 run's Jacobian figure has 42 panels): no layout engine, but one
pass that measures each panel's decorations and sets the grid's margins and gaps
(:func:`_fit_grid`); the major ticks of a linear axis drawn as three artists
(:class:`_LightAxis`: marks, grid lines, labels) instead of a matplotlib ``Tick`` (five
artists) per value; every series reduced to its first, lowest, highest and last sample per
pixel column (:func:`_envelope`: peaks stay); each string laid out and measured once per
process (:class:`_Renderer`), the garbage collector paused while a figure lives
(:func:`_gc_paused`); the PNG encoded as RGB at zlib level 3.
"""

from __future__ import annotations

import contextlib
import functools
import gc
import io
import threading
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, cast, get_args

import matplotlib
import numpy as np
from matplotlib.axes import Axes
from matplotlib.axis import Axis
from matplotlib.backend_bases import RendererBase
from matplotlib.backends.backend_agg import FigureCanvasAgg, RendererAgg, get_hinting_flag
from matplotlib.cbook import is_math_text
from matplotlib.collections import LineCollection
from matplotlib.colors import to_rgba
from matplotlib.figure import Figure
from matplotlib.font_manager import FontProperties
from matplotlib.lines import Line2D
from matplotlib.patches import Patch
from matplotlib.text import Text
from matplotlib.ticker import (
    Formatter,
    Locator,
    MaxNLocator,
    NullFormatter,
    NullLocator,
    ScalarFormatter,
)
from matplotlib.transforms import Bbox, ScaledTranslation
from PIL import Image
from pydantic import BaseModel

from server.figure_rows import RowTotals
from server.sim.columns import SampleTable
from server.sim.config import JOINT_NAMES

FigureKind = Literal["joints", "error", "jacobian", "effort"]
FIGURE_KINDS: tuple[str, ...] = get_args(FigureKind)
"""Known figure kinds: ``joints`` (θ of every active joint with its range), ``error``
(x, x_d and e per feature), ``jacobian`` (Ĵ vs the true image Jacobian, one panel per
entry: an m × n grid), ``effort`` (each active joint's share of the motion and its torque)."""

POINTS_PER_COLUMN = 4
"""A series longer than this many samples per pixel column of its panel is drawn as its
first, lowest, highest and last sample in each column (:func:`_envelope`) [-]."""

PNG_COMPRESS_LEVEL = 3
"""zlib level of the PNGs: as small as level 6 for these figures (few colours, long runs),
in about half the time [-]."""

MAX_COMPARE = 8
"""Most runs one comparison figure overlays."""

MIN_JOINT_SPAN_DEG = 2.0
"""Smallest y span of a joint-angle axis [deg]: a joint that hardly moves is drawn flat
(centred in at least this span), not autoscaled until µ-degree noise looks like motion."""

NEAR_LIMIT_SPANS = 2.0
"""A joint's panel shows a limit of its range when the limit is within this many times the
span the joint moved over (else the limit is named in the panel, with its distance) [-]."""

MAX_SIZE_PX = 2400
"""Largest width or height of a figure [px] (the routes' bound too)."""

_TITLES = {
    "joints": "Joint angles θ of the active joints [deg], Φ2 ranges shaded",
    "error": "Image feature x, target x_d and error e = x − x_d per feature [px]",
    "jacobian": "Estimated Ĵ vs true image Jacobian J, one panel per entry [px/deg]",
    "effort": "Each active joint's share of the motion [%] and its servo torque [N·m]",
}
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
_JOINT_COLORS = ("#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2")
"""One colour per PA10 joint (joint j: index j − 1), the same in every figure."""
_RANGE_COLOR = "#2ca02c"
_LOCK = threading.Lock()


class FigureError(ValueError):
    """A figure cannot be drawn from the given arguments (unknown kind, bad run count...)."""


@dataclass(frozen=True)
class RunSeries:
    """One run's stored data, ready to plot.

    Attributes:
        columns: Sample column names in row order (C of them).
        rows: Samples, shape (N, C), float64; N may be 0 (nothing recorded yet).
        config: The run's configuration as stored (JSON dict) or a RunConfig.
        label: Legend text of the run (e.g. its short id and preset).
        summary: The run's stored summary (``RunSummary`` as a dict) once it has ended,
            else None: the ``effort`` figure then computes the shares from ``rows``.
        totals: Exact sums over every cycle when ``rows`` are a long run reduced per
            bucket of cycles (:func:`server.figure_rows.reduce_batches`: its rows keep
            every peak but no longer sum to the run's Σ|u| or RMS τ); None: ``rows`` are
            the run's rows.
    """

    columns: Sequence[str]
    rows: np.ndarray
    config: Mapping[str, Any] | BaseModel
    label: str = ""
    summary: Mapping[str, Any] | None = None
    totals: RowTotals | None = None

    def config_dict(self) -> dict[str, Any]:
        """The configuration as a plain dict."""
        if isinstance(self.config, BaseModel):
            return self.config.model_dump(mode="json")
        return dict(self.config)

    def table(self) -> SampleTable:
        """The rows, read by column name."""
        return SampleTable(self.columns, self.rows)

    def column(self, name: str) -> np.ndarray | None:
        """Column ``name`` with every row (shape (N,)), or None (no rows, no such column).

        Drawn through :func:`_envelope`, which keeps every peak of a long run.
        """
        if self.rows.ndim != 2 or self.rows.shape[0] == 0 or name not in self.columns:
            return None
        return self.table()[name]

    def active_joints(self) -> list[int]:
        """Active joints (1-based), from the ``u_{j}_deg`` columns, else from the config."""
        found = list(self.table().active_joints)
        return found or [int(j) for j in self.config_dict().get("active_joints", [])]

    def n_features(self) -> int:
        """Number of image features, from the ``e_{i}_px`` columns, else from the config."""
        return self.table().m or len(self.config_dict().get("features", []))

    def feature_name(self, i: int) -> str:
        """Name (e.g. 'v' or 'c0.u') of feature i (1-based), or ``f{i}`` when unknown."""
        features = self.config_dict().get("features") or []
        return str(features[i - 1]) if 0 < i <= len(features) else f"f{i}"

    def joint_range_deg(self, joint: int) -> tuple[float, float] | None:
        """(min, max) of joint ``joint`` (1-based) used by Φ2 [deg], or None."""
        ranges = self.config_dict().get("joint_ranges_deg") or {}
        value = ranges.get(JOINT_NAMES[joint - 1])
        return (float(value[0]), float(value[1])) if value is not None else None

    def motion_share(self) -> dict[int, float | None]:
        """Share of the commanded motion Σ|u| of each active joint [-] (None: nothing moved).

        The stored summary's ``motion_share`` when the run has one, else from the rows.
        """
        joints = self.active_joints()
        stored = (self.summary or {}).get("motion_share") or {}
        if stored:
            return {j: _finite(stored.get(JOINT_NAMES[j - 1])) for j in joints}
        moves = {}
        for j in joints:
            u = self.column(f"u_{j}_deg")
            i = self.totals.index(f"u_{j}_deg") if self.totals is not None else None
            if u is None:
                moves[j] = 0.0
            elif self.totals is not None and i is not None:  # reduced rows: the exact sum
                moves[j] = float(self.totals.abs_cumsum[-1, i])
            else:
                moves[j] = float(np.nansum(np.abs(u)))
        total = sum(moves.values())
        return {j: (v / total if total > 0 else None) for j, v in moves.items()}

    def motion_so_far_deg(self, joint: int) -> np.ndarray | None:
        """Commanded motion Σ|u| of active joint ``joint`` from the first cycle up to each
        row's, shape (N,) [deg] (NaN counted as 0), or None (no rows, no such column)."""
        name = f"u_{joint}_deg"
        u = self.column(name)
        if u is None:
            return None
        i = self.totals.index(name) if self.totals is not None else None
        if self.totals is not None and i is not None:
            return self.totals.abs_cumsum[:, i]
        return np.cumsum(np.nan_to_num(np.abs(u)))

    def torque_Nm(self) -> dict[int, tuple[float, float] | None]:
        """(RMS, peak |τ|) of each active joint over the run [N·m], None without samples.

        Reduced rows keep every bucket's extremes (the peak) and :attr:`totals` the RMS.
        """
        out: dict[int, tuple[float, float] | None] = {}
        for j in self.active_joints():
            tau = self.column(f"tau_{j}_Nm")
            finite = tau[np.isfinite(tau)] if tau is not None else np.empty(0)
            rms = self.totals.rms(f"tau_{j}_Nm") if self.totals is not None else None
            if rms is None and finite.size:
                rms = float(np.sqrt(np.mean(finite**2)))
            out[j] = (rms, float(np.abs(finite).max())) if rms is not None and finite.size else None
        return out


def _finite(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


def _envelope(t: np.ndarray, y: np.ndarray, columns: int) -> tuple[np.ndarray, np.ndarray]:
    """(t, y) reduced, when longer than :data:`POINTS_PER_COLUMN` samples per column, to the
    first, lowest, highest and last sample of each of ``columns`` equal slices of t (the M4
    aggregation of Jugel et al., VLDB 2014): drawn ``columns`` pixels wide, the line covers
    the same pixels as every sample would, so no peak is lost (a stride would drop them).
    A slice's first NaN is kept too, so gaps stay gaps. t must be finite and increasing;
    else, or when short enough, (t, y) is returned as it is.
    """
    n = y.shape[0]
    if columns < 1 or n <= POINTS_PER_COLUMN * columns or t.shape != y.shape:
        return t, y
    span = float(t[-1] - t[0])
    if not (np.isfinite(span) and span > 0) or not np.all(np.diff(t) >= 0):
        return t, y
    slot = np.minimum(((t - t[0]) * (columns / span)).astype(np.int64), columns - 1)
    starts = np.flatnonzero(np.r_[True, slot[1:] != slot[:-1]])  # first sample of a slice
    ends = np.r_[starts[1:], n] - 1
    finite = np.isfinite(y)
    order = np.lexsort((np.where(finite, y, np.inf), slot))  # by slice, then value (NaN last)
    lows = order[starts]  # slices are runs of samples: sorted, they start where they did
    n_finite = np.add.reduceat(finite.astype(np.int64), starts)
    highs = order[starts + np.maximum(n_finite - 1, 0)]
    gaps = np.flatnonzero(~finite)
    first_gaps = gaps[np.r_[True, slot[gaps][1:] != slot[gaps][:-1]]] if gaps.size else gaps
    keep = np.unique(np.concatenate([starts, ends, lows, highs, first_gaps]))
    return t[keep], y[keep]


def _plot(ax: Axes, t: np.ndarray, y: np.ndarray, columns: int, **style: Any) -> None:
    """``ax.plot(t, y, **style)`` of the series' :func:`_envelope` over ``columns`` pixels."""
    ax.plot(*_envelope(np.asarray(t, dtype=float), np.asarray(y, dtype=float), columns), **style)


def _columns(fig: Figure, panels_across: int) -> int:
    """Pixel columns of a panel, at most: the figure's width shared by the panels across."""
    return max(1, int(fig.bbox.width / max(1, panels_across)))


def _width(idx: int, n_runs: int) -> float:
    """Line width [pt] of run ``idx``: earlier runs wider, so identical curves stay visible."""
    return 1.4 + 1.6 * (n_runs - 1 - idx) / max(1, n_runs - 1)


def _joint_label(j: int) -> str:
    return f"{JOINT_NAMES[j - 1].upper()} (joint {j})"


def _union(lists: Sequence[Sequence[int]]) -> list[int]:
    return sorted({v for items in lists for v in items})


def _no_data(ax: Axes) -> None:
    ax.text(
        0.5,
        0.5,
        "no samples yet",
        ha="center",
        va="center",
        transform=ax.transAxes,
        color="#888888",
    )


def _ensure_span(ax: Axes, span: float) -> None:
    """Widen the y limits of ``ax`` to at least ``span`` (data units), centred on them."""
    lo, hi = ax.get_ylim()
    if not (np.isfinite(lo) and np.isfinite(hi)) or hi - lo >= span:
        return
    mid = 0.5 * (lo + hi)
    ax.set_ylim(mid - 0.5 * span, mid + 0.5 * span)


def _joint_grid(n: int) -> tuple[int, int]:
    """(rows, columns) of the joint panels: one column up to 3 joints, else two."""
    cols = 1 if n <= 3 else 2
    return -(-n // cols), cols


def figure_size_px(kind: str, m: int, n: int, n_runs: int = 1) -> tuple[int, int]:
    """Default (width, height) [px] of figure ``kind`` for m features and n active joints.

    The size grows with the panels: ``joints`` one panel per joint (two columns from 4
    joints on), ``error`` one row per feature, ``jacobian`` an m × n grid, ``effort`` two
    bar panels (and two time panels for one run). A comparison adds room for its legend.
    """
    check_kind(kind)
    m, n = max(1, m), max(1, n)
    if kind == "joints":
        rows, cols = _joint_grid(n)
        size = (960 if cols == 1 else 1200, 110 + 170 * rows)
    elif kind == "error":
        size = (1100, max(360, 110 + 160 * m))
    elif kind == "jacobian":
        size = (max(960, 110 + 190 * n), max(360, 110 + 150 * m))
    else:
        size = (max(960, 560 + 90 * n), 460 if n_runs > 1 else 820)
    width, height = size
    if n_runs > 1:
        height += 60
    return min(width, MAX_SIZE_PX), min(height, MAX_SIZE_PX)


def _shape(runs: Sequence[RunSeries]) -> tuple[int, int]:
    """(m, n) over the runs: the most features, the union of the active joints."""
    m = max([r.n_features() for r in runs] + [1])
    n = len(_union([r.active_joints() for r in runs])) or 1
    return m, n


def _show_limits(ax: Axes, ranges: Sequence[tuple[float, float]]) -> list[str]:
    """Fit the y view to the joint's motion; keep a range limit in view only when it is
    near (:data:`NEAR_LIMIT_SPANS`); return the far limits, named with their distance."""
    lines = [ln.get_ydata() for ln in ax.get_lines() if ln.get_gid() != "range"]
    data = np.concatenate([np.asarray(y, dtype=float) for y in lines]) if lines else np.empty(0)
    data = data[np.isfinite(data)]
    if not data.size:
        return []
    d_lo, d_hi = float(data.min()), float(data.max())
    span = max(d_hi - d_lo, MIN_JOINT_SPAN_DEG)
    mid = 0.5 * (d_lo + d_hi)
    lo, hi = min(d_lo, mid - 0.5 * span), max(d_hi, mid + 0.5 * span)
    notes = []
    for r_lo, r_hi in ranges:
        if d_lo - r_lo <= NEAR_LIMIT_SPANS * span:
            lo = min(lo, r_lo)
        else:
            notes.append(f"lower limit {r_lo:g}° {d_lo - r_lo:.3g}° below")
        if r_hi - d_hi <= NEAR_LIMIT_SPANS * span:
            hi = max(hi, r_hi)
        else:
            notes.append(f"upper limit {r_hi:g}° {r_hi - d_hi:.3g}° above")
    pad = 0.06 * (hi - lo)
    ax.set_ylim(lo - pad, hi + pad)
    return notes


def _grid(fig: Figure, rows: int, cols: int, count: int) -> list[Axes]:
    """``count`` axes in a rows × cols grid sharing x (per column: every panel shows the
    same time span); unused cells removed, and the panel above a removed one shows the x
    axis."""
    axes = fig.subplots(rows, cols, sharex="col", squeeze=False)
    out: list[Axes] = []
    for idx in range(rows * cols):
        r, c = divmod(idx, cols)
        ax = axes[r, c]
        if idx >= count:
            ax.remove()
            if r > 0:
                above = axes[r - 1, c]
                above.xaxis.set_tick_params(labelbottom=True)
                above.set_xlabel("t [s]")
            continue
        out.append(ax)
        if r == rows - 1:
            ax.set_xlabel("t [s]")
    return out


def _draw_joints(fig: Figure, runs: Sequence[RunSeries]) -> None:
    joints = _union([r.active_joints() for r in runs]) or [1]
    rows, cols = _joint_grid(len(joints))
    axes = _grid(fig, rows, cols, len(joints))
    single = len(runs) == 1
    columns = _columns(fig, cols)
    for ax, j in zip(axes, joints, strict=True):
        shaded: set[tuple[float, float]] = set()
        any_data = False
        for idx, run in enumerate(runs):
            color = _COLORS[idx % len(_COLORS)]
            rng = run.joint_range_deg(j) if j in run.active_joints() else None
            if rng is not None and rng not in shaded:
                shaded.add(rng)
                ax.axhspan(*rng, color=_RANGE_COLOR, alpha=0.15, lw=0)
                for v in rng:
                    ax.axhline(v, color=_RANGE_COLOR, lw=0.8, ls="--", gid="range")
            t, theta = run.column("t_s"), run.column(f"theta_{j}_deg")
            if t is None or theta is None:
                continue
            any_data = True
            _plot(ax, t, theta, columns, color=color, lw=_width(idx, len(runs)))
        notes = _show_limits(ax, sorted(shaded)) if any_data else []
        if not any_data:
            _no_data(ax)
        ranges = ", ".join(f"{lo:g}–{hi:g}°" for lo, hi in sorted(shaded))
        head = f"Φ2 range {ranges} (shaded)" if shaded else "no Φ2 range"
        ax.set_title("; ".join([head, *notes]), fontsize="x-small", loc="left")
        ax.set_ylabel(f"{_joint_label(j)}\nθ [deg]", fontsize="small")
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(True, alpha=0.3)
    if not single:
        _run_legend(fig, runs)


def _feature_label(runs: Sequence[RunSeries], i: int) -> str:
    """Name of feature row i (1-based) in every run that has it: 'v', or 'v | c0.u' when
    overlaid runs track different features in that row (a row is the runs' i-th feature)."""
    names = [r.feature_name(i) for r in runs if i <= r.n_features()]
    return " | ".join(dict.fromkeys(names)) or runs[0].feature_name(i)


def _draw_error(fig: Figure, runs: Sequence[RunSeries]) -> None:
    n_feat = max([r.n_features() for r in runs] + [1])
    axes = fig.subplots(n_feat, 2, sharex="col", squeeze=False)
    single = len(runs) == 1
    columns = _columns(fig, 2)
    for i in range(1, n_feat + 1):
        ax_x, ax_e = axes[i - 1, 0], axes[i - 1, 1]
        name = _feature_label(runs, i)
        any_data = False
        for idx, run in enumerate(runs):
            color = _COLORS[idx % len(_COLORS)]
            t = run.column("t_s")
            x, xd, e = (run.column(f"{p}_{i}_px") for p in ("x", "xd", "e"))
            if t is None or x is None or xd is None or e is None:
                continue
            any_data = True
            lw = _width(idx, len(runs))
            _plot(ax_x, t, x, columns, color=color, lw=lw, label="x (measured)" if single else None)
            _plot(
                ax_x,
                t,
                xd,
                columns,
                color=color if not single else "#555555",
                lw=1.0,
                ls="--",
                label="x_d (target)" if single else None,
            )
            _plot(ax_e, t, e, columns, color=color, lw=lw)
            tol = float(run.config_dict().get("settle_tolerance_px", 0.0) or 0.0)
            if tol > 0 and idx == 0:
                ax_e.axhspan(
                    -tol,
                    tol,
                    color=_RANGE_COLOR,
                    alpha=0.15,
                    lw=0,
                    label=f"settled: |e| < {tol:g} px",
                )
        for ax in (ax_x, ax_e):
            ax.grid(True, alpha=0.3)
            if not any_data:
                _no_data(ax)
        ax_x.set_ylabel(f"{name} [px]", fontsize="small")
        ax_e.set_ylabel(f"e {name} [px]", fontsize="small")
        if any_data and single and i == 1:
            ax_x.legend(loc="best", fontsize="x-small")
            ax_e.legend(loc="best", fontsize="x-small")
    axes[0, 0].set_title("feature x and target x_d", fontsize="small")
    axes[0, 1].set_title("error e = x − x_d", fontsize="small")
    for ax in axes[-1]:
        ax.set_xlabel("t [s]")
    if not single:
        _run_legend(fig, runs, extra=[("x_d (target)", "--")])


def _draw_jacobian(fig: Figure, runs: Sequence[RunSeries]) -> None:
    joints = _union([r.active_joints() for r in runs]) or [1]
    n_feat = max([r.n_features() for r in runs] + [1])
    axes = fig.subplots(n_feat, len(joints), sharex="col", squeeze=False)
    single = len(runs) == 1
    big = n_feat * len(joints) > 4
    columns = _columns(fig, len(joints))
    for i in range(1, n_feat + 1):
        for col, j in enumerate(joints):
            ax = axes[i - 1, col]
            any_data = False
            for idx, run in enumerate(runs):
                color = _COLORS[idx % len(_COLORS)]
                t = run.column("t_s")
                jhat, jtrue = run.column(f"Jhat_{i}_{j}"), run.column(f"Jtrue_{i}_{j}")
                if t is None or jhat is None:
                    continue
                any_data = True
                lw = _width(idx, len(runs))
                label = "Ĵ (estimate)" if single else None
                _plot(ax, t, jhat, columns, color=color, lw=lw, label=label)
                if jtrue is not None:
                    _plot(
                        ax,
                        t,
                        jtrue,
                        columns,
                        color="#555555" if single else color,
                        lw=1.0,
                        ls="--",
                        label="J (true)" if single else None,
                    )
            if not any_data:
                _no_data(ax)
            feature = _feature_label(runs, i)
            ax.set_title(f"∂{feature}/∂θ {JOINT_NAMES[j - 1].upper()}", fontsize=8 if big else 10)
            ax.set_ylabel(f"{feature} [px/deg]" if col == 0 else "[px/deg]", fontsize="small")
            ax.grid(True, alpha=0.3)
            if big:
                ax.tick_params(labelsize=7)
                ax.yaxis.set_major_locator(MaxNLocator(4))
            if single and any_data and not big and i == 1 and col == 0:
                ax.legend(loc="best", fontsize="small")
            if i == n_feat:
                ax.set_xlabel("t [s]")
    if not single:
        _run_legend(fig, runs, extra=[("Ĵ (estimate)", "-"), ("J (true)", "--")])
    elif big:
        fig.legend(
            handles=[
                Line2D([], [], color=_COLORS[0], lw=1.6, label="Ĵ (estimate)"),
                Line2D([], [], color="#555555", lw=1.0, ls="--", label="J (true)"),
            ],
            loc="lower center",
            ncol=2,
            fontsize="small",
            frameon=False,
        )


def _joint_color(j: int) -> str:
    """The colour of PA10 joint ``j`` (1 … 7) in every figure."""
    return _JOINT_COLORS[(j - 1) % len(_JOINT_COLORS)]


_PEAK_STYLE: dict[str, Any] = {"alpha": 0.4, "hatch": "///", "linewidth": 0.8}
"""A single run's peak-torque bar beside its RMS bar: the joint's colour, lighter and hatched
(the bars' colours are the joints', as in the lines below them)."""


def _bars(
    ax: Axes,
    joints: Sequence[int],
    values: Sequence[Sequence[float]],
    labels: Sequence[str],
    colors: Sequence[str | Sequence[str]],
    styles: Sequence[Mapping[str, Any]] | None = None,
) -> None:
    """Grouped bars: one group per joint, one bar per series (NaN: no bar).

    A series' colour is one colour (its run's) or one per joint; ``styles`` (one per series)
    add bar properties: a hatch, an alpha (of the fill, the edge stays opaque).
    """
    x = np.arange(len(joints), dtype=float)
    k = max(1, len(values))
    width = 0.8 / k
    for idx, (vals, label, color) in enumerate(zip(values, labels, colors, strict=True)):
        style = dict(styles[idx]) if styles is not None else {}
        alpha = style.pop("alpha", 1.0)
        base = [color] if isinstance(color, str) else list(color)
        face = [to_rgba(c, alpha) for c in base]
        edge = [to_rgba(c) for c in base] if style else None  # a hatch is drawn in the edge's
        ax.bar(
            x - 0.4 + width * (idx + 0.5),
            vals,
            width,
            color=face,
            edgecolor=edge,
            label=label,
            **style,
        )
    ax.set_xticks(x, [JOINT_NAMES[j - 1].upper() for j in joints])
    ax.set_xlabel("active joint")
    ax.grid(True, axis="y", alpha=0.3)


def _draw_effort(fig: Figure, runs: Sequence[RunSeries]) -> None:
    joints = _union([r.active_joints() for r in runs]) or [1]
    single = len(runs) == 1
    if single:
        grid = fig.subplots(2, 2, squeeze=False)
        share_ax, tau_ax, motion_ax, tau_t_ax = grid[0, 0], grid[0, 1], grid[1, 0], grid[1, 1]
    else:
        row = fig.subplots(1, 2, squeeze=False)[0]
        share_ax, tau_ax = row[0], row[1]
    shares, rms, peak, labels, colors = [], [], [], [], []
    for idx, run in enumerate(runs):
        share, tau = run.motion_share(), run.torque_Nm()
        shares.append([100 * (share.get(j) or np.nan) for j in joints])
        rms.append([(tau.get(j) or (np.nan, np.nan))[0] for j in joints])
        peak.append([(tau.get(j) or (np.nan, np.nan))[1] for j in joints])
        labels.append(run.label or f"run {idx + 1}")
        colors.append(_COLORS[idx % len(_COLORS)])
    if single:
        per_joint = [_joint_color(j) for j in joints]
        _bars(share_ax, joints, shares, ["Σ|u| share"], [per_joint])
        _bars(
            tau_ax,
            joints,
            [rms[0], peak[0]],
            ["RMS τ", "peak |τ|"],
            [per_joint, per_joint],
            [{}, _PEAK_STYLE],
        )
        key = "#777777"  # the legend tells RMS from peak by fill, not by a joint's colour
        tau_ax.legend(
            handles=[
                Patch(facecolor=key, label="RMS τ"),
                Patch(
                    facecolor=to_rgba(key, _PEAK_STYLE["alpha"]),
                    edgecolor=key,
                    hatch=_PEAK_STYLE["hatch"],
                    label="peak |τ|",
                ),
            ],
            loc="best",
            fontsize="x-small",
        )
    else:
        _bars(share_ax, joints, shares, labels, colors)
        _bars(tau_ax, joints, rms, labels, colors)
        _run_legend(fig, runs)
    share_ax.set_ylabel("share of the commanded motion Σ|u| [%]", fontsize="small")
    share_ax.set_ylim(0, 100)
    share_ax.set_title("motion share per joint", fontsize="small")
    tau_ax.set_ylabel(
        "servo torque [N·m] (log)" if single else "RMS τ [N·m] (log)", fontsize="small"
    )
    tau_ax.set_title("torque per joint (gravity load included)", fontsize="small")
    if np.isfinite(np.asarray(rms + peak, dtype=float)).any():
        tau_ax.set_yscale("log")
    if not single:
        return
    run = runs[0]
    t = run.column("t_s")
    columns = _columns(fig, 2)
    for j in joints:
        color = _joint_color(j)
        motion, tau_t = run.motion_so_far_deg(j), run.column(f"tau_{j}_Nm")
        name = JOINT_NAMES[j - 1].upper()
        if t is not None and motion is not None:
            _plot(motion_ax, t, motion, columns, color=color, label=name)
        if t is not None and tau_t is not None:
            _plot(tau_t_ax, t, tau_t, columns, color=color, lw=1.0, label=name)
    if t is None:
        _no_data(motion_ax)
        _no_data(tau_t_ax)
    else:
        tau_t_ax.set_yscale("symlog", linthresh=0.1)
        motion_ax.legend(loc="upper left", fontsize="x-small", ncol=2)
    motion_ax.set_ylabel("commanded motion Σ|u| so far [deg]", fontsize="small")
    motion_ax.set_title("cumulative motion per joint", fontsize="small")
    tau_t_ax.set_ylabel("τ [N·m] (symlog)", fontsize="small")
    tau_t_ax.set_title("servo torque per joint", fontsize="small")
    for ax in (motion_ax, tau_t_ax):
        ax.set_xlabel("t [s]")
        ax.grid(True, alpha=0.3)


def _changed(start: float, end: float) -> str:
    return f"{start:g}" if end == start else f"{start:g}→{end:g}"


def run_label(
    run_id: str,
    preset: str | None,
    config: Mapping[str, Any],
    changes: Sequence[Mapping[str, Any]] = (),
) -> str:
    """Legend text of a stored run: short id, preset, α and K.

    ``changes``: the payloads of the run's ``set`` events in order (the fields a live
    change set, RunConfig units; the stored config is the one submitted). A value the
    run ended with other than it started with reads ``start→end``, per α component
    (e.g. ``α=(0, 2e-05→4e-05, 1) K=0.05``).
    """
    alpha0 = [float(a) for a in config.get("alpha", ())]
    alpha = list(alpha0)
    gain0 = None if config.get("gain") is None else float(config["gain"])
    gain = gain0
    for change in changes:
        if change.get("alpha") is not None:
            alpha = [float(a) for a in change["alpha"]]
        if change.get("gain") is not None:
            gain = float(change["gain"])
    if len(alpha) == len(alpha0):
        a_text = ", ".join(_changed(a, b) for a, b in zip(alpha0, alpha, strict=True))
    else:
        a_text = ", ".join(f"{a:g}" for a in alpha)
    k_text = "?" if gain0 is None or gain is None else _changed(gain0, gain)
    return f"{run_id[:8]} {preset or 'custom'} α=({a_text}) K={k_text}"


def _run_legend(
    fig: Figure, runs: Sequence[RunSeries], extra: Sequence[tuple[str, str]] = ()
) -> None:
    handles = [
        Line2D([], [], color=_COLORS[idx % len(_COLORS)], lw=2, label=run.label or f"run {idx + 1}")
        for idx, run in enumerate(runs)
    ]
    handles += [Line2D([], [], color="#555555", ls=ls, lw=1.2, label=text) for text, ls in extra]
    fig.legend(
        handles=handles,
        loc="lower center",
        ncol=_legend_columns(fig, [str(h.get_label()) for h in handles], "small"),
        fontsize="small",
        frameon=False,
    )


MAX_LEGEND_COLUMNS = 5
"""Most entries side by side in a figure's legend (more wrap to further rows)."""


def _legend_columns(fig: Figure, labels: Sequence[str], fontsize: str) -> int:
    """The most legend columns (≤ MAX_LEGEND_COLUMNS) whose rows fit the figure's width.

    Each entry is its handle, the pad and its label (measured as it is drawn:
    :func:`_text_size`); the legend fills its columns as ``np.array_split`` splits the
    entries, each column as wide as its widest entry, ``columnspacing`` between them.
    """
    if len(labels) <= 1:
        return 1
    prop = FontProperties(size=fontsize)
    dpi = fig.dpi
    em = prop.get_size_in_points() * dpi / 72
    rc = matplotlib.rcParams
    handle = (rc["legend.handlelength"] + rc["legend.handletextpad"]) * em
    widths = [handle + _text_size(text, prop.copy(), dpi)[0] for text in labels]
    room = fig.bbox.width - 2 * (rc["legend.borderpad"] * em + _PAD_PT * dpi / 72)
    for ncol in range(min(len(labels), MAX_LEGEND_COLUMNS), 1, -1):
        columns = [c for c in np.array_split(np.asarray(widths), ncol) if len(c)]
        if sum(c.max() for c in columns) + (ncol - 1) * rc["legend.columnspacing"] * em <= room:
            return ncol
    return 1


_PAD_PT = 3.0
"""Room between a panel's decorations and its neighbours', and at the figure's edges [pt]
(twice this between two panels, as constrained layout pads)."""

_MIN_PANEL_PX = 8.0
"""Smallest width or height of a panel [px]: a figure too small for its decorations
shrinks the margins and gaps instead (its text then overlaps, as with a layout engine)."""


_XY: tuple[Literal["x", "y"], ...] = ("x", "y")


class _OffsetOnly(NullFormatter):
    """Formatter of an axis whose tick labels a :class:`_LightAxis` draws: no labels, but
    the axis' offset text (e.g. ``1e−3``, ``+5``), which matplotlib places and keeps the
    titles clear of."""

    def __init__(self) -> None:
        super().__init__()
        self.offset = ""

    def get_offset(self) -> str:
        return self.offset


class _LightAxis:
    """The major ticks of one linear axis as three artists: the marks (one Line2D of
    markers), the grid lines (one LineCollection) and a Text per label, with the axis'
    own locator, formatter and tick parameters (size, pad, colours, label font).

    Matplotlib draws a ``Tick`` per value (two marks, a grid line, two labels, each an
    artist with its own transforms), builds them while drawing and measures each several
    times (for the title, label and offset positions): in a 42-panel figure most of the
    time. These draw the same marks, lines and labels at the same places, and are updated
    in place when the panel's size changes its ticks. An axis with a minor locator, ticks
    on its other side, another scale or formatter, or an offset text on the x axis (it
    would go below the labels) keeps matplotlib's ticks.
    """

    def __init__(self, ax: Axes, which: Literal["x", "y"]) -> None:
        self.ax, self.which = ax, which
        self.axis: Axis = ax.xaxis if which == "x" else ax.yaxis
        self.locator: Locator = self.axis.get_major_locator()
        self.formatter: Formatter = self.axis.get_major_formatter()
        tick = self.axis.majorTicks[0]  # the axis' tick parameters
        self.mark, self.grid, self.label = tick.tick1line, tick.gridline, tick.label1
        base_pad: float = cast(Any, tick).get_pad()  # [pt] (its stub says None)
        self.pad_pt = base_pad + tick.get_tick_padding()
        self.offset = _OffsetOnly()
        self.shown: list[tuple[float, str]] | None = None
        self.grid_lines: LineCollection | None = None
        self.marks: Line2D | None = None
        self.texts: list[Text] = []
        self.sizes: list[tuple[float, float]] = []  # of the texts [px]

    @staticmethod
    def eligible(ax: Axes, which: Literal["x", "y"]) -> bool:
        """Whether the axis' ticks can be drawn light (see the class)."""
        axis = ax.xaxis if which == "x" else ax.yaxis
        tick = axis.majorTicks[0]
        return (
            axis.get_visible()
            and axis.get_scale() == "linear"
            and isinstance(axis.get_major_locator(), MaxNLocator)
            and isinstance(axis.get_major_formatter(), ScalarFormatter)
            and isinstance(axis.get_minor_locator(), NullLocator)
            and not tick.tick2line.get_visible()
            and not tick.label2.get_visible()
        )

    def take_over(self) -> None:
        """Leave the axis no ticks of its own (only its offset text)."""
        self.axis.set_major_locator(NullLocator())
        self.axis.set_major_formatter(self.offset)

    def give_back(self) -> None:
        """Remove the light ticks; the axis draws its own again."""
        for artist in [self.grid_lines, self.marks, *self.texts]:
            if artist is not None:
                artist.remove()
        self.grid_lines, self.marks, self.texts = None, None, []
        self.axis.set_major_locator(self.locator)
        self.axis.set_major_formatter(self.formatter)

    def update(self) -> Literal["same", "changed", "unfit"]:
        """Draw the ticks for the axis' current view and size: ``same`` ticks as before,
        ``changed`` (or first drawn), or ``unfit``: nothing drawn, the x axis needs an
        offset text (give it back)."""
        axis, is_x = self.axis, self.which == "x"
        lo, hi = sorted(axis.get_view_interval())
        self.locator.set_axis(axis)
        self.formatter.set_axis(axis)
        locs = [float(v) for v in self.locator()]
        labels = self.formatter.format_ticks(locs)
        self.offset.offset = self.formatter.get_offset()
        if is_x and self.offset.offset:
            return "unfit"
        tol = 1e-10 * (hi - lo)  # as matplotlib keeps a tick that is only rounded out
        shown = [(v, s) for v, s in zip(locs, labels, strict=True) if lo - tol <= v <= hi + tol]
        if shown == self.shown:
            return "same"
        self.shown = shown
        self._draw(shown)
        self._place_label()
        return "changed"

    def _draw(self, shown: Sequence[tuple[float, str]]) -> None:
        ax, is_x = self.ax, self.which == "x"
        values = [v for v, _ in shown]
        zorder = self.axis.get_zorder()
        if self.grid.get_visible():
            ends = [((v, 0.0), (v, 1.0)) if is_x else ((0.0, v), (1.0, v)) for v in values]
            if self.grid_lines is None:
                self.grid_lines = LineCollection(
                    [],
                    colors=[self.grid.get_color()],
                    linewidths=self.grid.get_linewidth(),
                    linestyles=self.grid.get_linestyle(),
                    alpha=self.grid.get_alpha(),
                    zorder=zorder,
                    transform=ax.get_xaxis_transform("grid")
                    if is_x
                    else ax.get_yaxis_transform("grid"),
                )
                ax.add_collection(self.grid_lines, autolim=False)
            self.grid_lines.set_segments(ends)
        if self.mark.get_visible():
            if self.marks is None:
                self.marks = Line2D(
                    [],
                    [],
                    transform=ax.get_xaxis_transform("tick1")
                    if is_x
                    else ax.get_yaxis_transform("tick1"),
                    linestyle="none",
                    marker=self.mark.get_marker(),
                    markersize=self.mark.get_markersize(),
                    markeredgewidth=self.mark.get_markeredgewidth(),
                    markeredgecolor=self.mark.get_markeredgecolor(),
                    zorder=zorder,
                    clip_on=False,
                    gid=f"tick-marks-{self.which}",
                )
                ax.add_artist(self.marks)
            zeros = [0.0] * len(values)
            self.marks.set_data(values if is_x else zeros, zeros if is_x else values)
        wanted = [(v, s) for v, s in shown if s] if self.label.get_visible() else []
        while len(self.texts) > len(wanted):
            self.texts.pop().remove()
        if len(self.texts) < len(wanted):
            trans, va, ha = (
                ax.get_xaxis_text1_transform(self.pad_pt)
                if is_x
                else ax.get_yaxis_text1_transform(self.pad_pt)
            )
            style: dict[str, Any] = {
                "transform": trans,
                "va": va,
                "ha": ha,
                "fontproperties": self.label.get_fontproperties(),
                "color": self.label.get_color(),
                "gid": f"tick-{self.which}",
            }
            self.texts += [ax.text(0.0, 0.0, "", **style) for _ in wanted[len(self.texts) :]]
        for text, (v, s) in zip(self.texts, wanted, strict=True):
            text.set_text(s)
            text.set_position((v, 0.0) if is_x else (0.0, v))

    def _place_label(self) -> None:
        """The axis label beside its tick labels (else the marks), ``labelpad`` away, as
        matplotlib places it; the labels' sizes from the font's metrics (:func:`_text_size`)."""
        ax, axis = self.ax, self.axis
        dpi = self._dpi()
        prop = self.label.get_fontproperties().copy()
        line = _text_size("lp", prop, dpi)[1]  # Text makes a line at least this tall
        self.sizes = [
            (w, max(h, line)) for w, h in (_text_size(t.get_text(), prop, dpi) for t in self.texts)
        ]
        reach = self.mark.get_markersize() * dpi / 72 if self.mark.get_visible() else 0.0
        if self.sizes:
            extent = max(h if self.which == "x" else w for w, h in self.sizes)
            reach = max(reach, self.pad_pt * dpi / 72 + extent)
        edge = -(reach + axis.labelpad * dpi / 72)
        fig = ax.get_figure(root=True)
        assert isinstance(fig, Figure)
        if self.which == "x":
            shift = ScaledTranslation(0.0, edge / dpi, fig.dpi_scale_trans)
            axis.set_label_coords(0.5, 0.0, ax.transAxes + shift)
        else:
            shift = ScaledTranslation(edge / dpi, 0.0, fig.dpi_scale_trans)
            axis.set_label_coords(0.0, 0.5, ax.transAxes + shift)

    def _dpi(self) -> float:
        fig = self.ax.get_figure(root=True)
        assert isinstance(fig, Figure)
        return float(fig.dpi)

    def extent(self) -> Bbox | None:
        """Where the marks and labels are drawn now [display px] (None: nothing drawn), from
        the labels' sizes, without laying a Text out."""
        if not self.shown:
            return None
        ax, is_x, box, dpi = self.ax, self.which == "x", self.ax.bbox, self._dpi()
        pad = self.pad_pt * dpi / 72
        mark = self.mark.get_markersize() * dpi / 72 if self.mark.get_visible() else 0.0
        boxes = [
            Bbox.from_extents(box.x0, box.y0 - mark, box.x1, box.y0)
            if is_x
            else Bbox.from_extents(box.x0 - mark, box.y0, box.x0, box.y1)
        ]
        wanted = [v for v, s in self.shown if s]
        if self.texts and len(wanted) == len(self.texts):
            zeros = np.zeros(len(wanted))
            trans = ax.get_xaxis_transform("tick1") if is_x else ax.get_yaxis_transform("tick1")
            xy = trans.transform(np.column_stack([wanted, zeros] if is_x else [zeros, wanted]))
            for (x, y), (w, h) in zip(xy, self.sizes, strict=True):
                boxes.append(
                    Bbox.from_extents(x - w / 2, y - pad - h, x + w / 2, y - pad)
                    if is_x
                    else Bbox.from_extents(x - pad - w, y - h / 2, x - pad, y + h / 2)
                )
        return Bbox.union(boxes)


@functools.lru_cache(maxsize=4096)
def _text_size(text: str, prop: FontProperties, dpi: float) -> tuple[float, float]:
    """(width, height) [px] of one line of ``text`` in font ``prop`` (pass a copy: it is a
    cache key) at ``dpi``, as Agg measures it (without its "lp" minimum height)."""
    w, h, _ = _metrics_renderer(dpi).get_text_width_height_descent(
        text, prop, ismath=is_math_text(text)
    )
    return float(w), float(h)


@functools.lru_cache(maxsize=8)
def _metrics_renderer(dpi: float) -> RendererAgg:
    """A 1 × 1 px Agg renderer: text metrics depend on the font and dpi only."""
    return _Renderer(1, 1, dpi)


TEXT_CACHE_SIZE = 8192
"""Strings whose layout (glyphs and positions) and metrics the figures keep per process,
each per font, size and dpi [-] (:class:`_Renderer`)."""


@functools.lru_cache(maxsize=TEXT_CACHE_SIZE)
def _glyphs(font: Any, size: float, dpi: float, text: str, flags: Any) -> tuple[Any, ...]:
    """The glyphs of one line of ``text`` in ``font`` (as :meth:`_Renderer._font` set it
    to ``size`` pt at ``dpi``), as Agg lays them out: (font, glyph, x, y) each."""
    items = cast(Any, font)._layout(text, flags=flags, features=None, language=None)
    return tuple((item.ft_object, item.glyph_index, item.x, item.y) for item in items)


@functools.lru_cache(maxsize=TEXT_CACHE_SIZE)
def _metrics(font: Any, size: float, dpi: float, text: str, flags: Any) -> tuple[float, ...]:
    """(width, height, descent) [px] of one line of ``text`` in ``font`` (set to ``size``
    pt at ``dpi``), as Agg measures it."""
    font.set_text(text, 0.0, flags=flags)
    w, h = font.get_width_height()
    return w / 64.0, h / 64.0, font.get_descent() / 64.0


class _Renderer(RendererAgg):
    """Agg, but each plain string is laid out (FreeType and HarfBuzz via matplotlib's
    ``FT2Font._layout``: ~1-2 ms a string in matplotlib 3.11) and measured once per font,
    size and dpi in the process (:data:`TEXT_CACHE_SIZE`), not once per draw: a 6 × 7
    figure draws ~260 strings, most of them (titles, units, tick values) again in the next
    figure. The glyphs are rendered as Agg renders them (``_draw_text_glyphs_and_boxes``);
    math text, font features or a language set on a Text, or a matplotlib without these
    internals draw as Agg does."""

    _FAST = hasattr(RendererAgg, "_draw_text_glyphs_and_boxes") and hasattr(
        RendererAgg, "_prepare_font"
    )

    def _font(self, prop: FontProperties) -> Any:
        return cast(Any, self)._prepare_font(prop)

    def draw_text(
        self,
        gc: Any,
        x: float,
        y: float,
        s: str,
        prop: FontProperties,
        angle: float,
        ismath: bool | str = False,
        mtext: Text | None = None,
    ) -> None:
        plain = self._FAST and ismath is False
        if plain and mtext is not None:
            plain = not cast(Any, mtext).get_fontfeatures() and not cast(Any, mtext).get_language()
        font = self._font(prop) if plain else None
        if font is None or not hasattr(font, "_layout"):
            super().draw_text(gc, x, y, s, prop, angle, ismath=ismath, mtext=mtext)
            return
        size = prop.get_size_in_points()
        glyphs = _glyphs(font, size, self.dpi, s, get_hinting_flag())
        cast(Any, self)._draw_text_glyphs_and_boxes(
            gc, x, y, angle, ((f, size, g, 0, 1, gx, gy) for f, g, gx, gy in glyphs), []
        )

    def get_text_width_height_descent(
        self, s: str, prop: FontProperties, ismath: bool | Literal["TeX"]
    ) -> tuple[float, float, float]:
        if not self._FAST or ismath is not False:
            return super().get_text_width_height_descent(s, prop, ismath)
        size = prop.get_size_in_points()
        w, h, d = _metrics(self._font(prop), size, self.dpi, s, get_hinting_flag())
        return w, h, d


class _Canvas(FigureCanvasAgg):
    """Agg's canvas with :class:`_Renderer`."""

    def get_renderer(self) -> RendererAgg:
        w, h = self.get_width_height(physical=True)
        key = w, h, self.figure.dpi
        if getattr(self, "_lastKey", None) != key:
            self.renderer = _Renderer(w, h, self.figure.dpi)
            self._lastKey = key
        return self.renderer


def _lighten(panels: Sequence[Axes]) -> list[_LightAxis]:
    """A :class:`_LightAxis` for each eligible axis of the panels, the axes taken over.

    Every locator and formatter is read before any is replaced: axes that share x share
    them."""
    light = [
        _LightAxis(ax, which) for ax in panels for which in _XY if _LightAxis.eligible(ax, which)
    ]
    for one in light:
        one.take_over()
    return light


def shown_tick_labels(ax: Axes, which: Literal["x", "y"]) -> list[Text]:
    """The tick labels axis ``which`` of ``ax`` draws, light or matplotlib's (its own
    ``get_xticklabels`` also lists those of ticks outside the view)."""
    light = [t for t in ax.texts if t.get_gid() == f"tick-{which}"]
    axis = ax.xaxis if which == "x" else ax.yaxis
    lo, hi = sorted(axis.get_view_interval())
    tol = 1e-10 * (hi - lo)
    side = 0 if which == "x" else 1
    return light + [
        t
        for t in (ax.get_xticklabels() if which == "x" else ax.get_yticklabels())
        if t.get_visible() and t.get_text() and lo - tol <= t.get_position()[side] <= hi + tol
    ]


def _cells(ax: Axes) -> tuple[int, int, int, int]:
    """(first row, last row, first column, last column) of a panel in its grid."""
    spec = ax.get_subplotspec()
    assert spec is not None
    return spec.rowspan.start, spec.rowspan.stop - 1, spec.colspan.start, spec.colspan.stop - 1


def _spread(extent: float, decorations: Sequence[float], count: int) -> list[float]:
    """``decorations`` [px] (margins and the gaps between ``count`` panels) as they are, or
    shrunk alike so that each panel keeps :data:`_MIN_PANEL_PX`."""
    room = extent - count * min(_MIN_PANEL_PX, extent / (2 * count))
    total = sum(decorations)
    scale = min(1.0, room / total) if total > 0 else 1.0
    return [d * scale for d in decorations]


def _panel_box(ax: Axes, light: Sequence[_LightAxis], renderer: RendererBase) -> Bbox:
    """Where panel ``ax`` and its decorations are drawn [display px]: with both its axes
    light and no y offset text, the union of the axes, the light ticks'
    :meth:`~_LightAxis.extent`, the axis labels and its own texts (titles); else
    matplotlib's tight box (which lays every tick label and title out again)."""
    if len(light) < 2 or any(one.offset.offset for one in light):
        tight = ax.get_tightbbox(renderer, for_layout_only=True)
        return tight if tight is not None else ax.bbox
    boxes = [ax.bbox.frozen()]
    for one in light:
        drawn = one.extent()
        if drawn is not None:
            boxes.append(drawn)
    texts = [ax.xaxis.label, ax.yaxis.label] + [
        a
        for a in ax.get_children()
        if isinstance(a, Text) and not str(a.get_gid() or "").startswith("tick-")
    ]
    boxes += [t.get_window_extent(renderer) for t in texts if t.get_visible() and t.get_text()]
    return Bbox.union(boxes)


def _grid_params(
    fig: Figure,
    panels: Sequence[Axes],
    light: Mapping[Axes, Sequence[_LightAxis]],
    title: Text | None,
    renderer: RendererBase,
) -> dict[str, float]:
    """``subplots_adjust`` arguments that fit every panel's ticks, labels and title, the
    figure's ``title`` (above) and legends (below), measured where they are drawn now."""
    first = panels[0].get_subplotspec()
    assert first is not None
    rows, cols = first.get_gridspec().get_geometry()
    width, height = fig.bbox.width, fig.bbox.height
    pad = _PAD_PT * fig.dpi / 72
    cells = {ax: _cells(ax) for ax in panels}
    taken = {
        (r, c)
        for r0, r1, c0, c1 in cells.values()
        for r in range(r0, r1 + 1)
        for c in range(c0, c1 + 1)
    }
    left: dict[Axes, float] = {}
    right: dict[Axes, float] = {}
    below: dict[Axes, float] = {}
    above: dict[Axes, float] = {}
    for ax in panels:
        tight, box = _panel_box(ax, light.get(ax, ()), renderer), ax.bbox
        left[ax], right[ax] = max(0.0, box.x0 - tight.x0), max(0.0, tight.x1 - box.x1)
        below[ax], above[ax] = max(0.0, box.y0 - tight.y0), max(0.0, tight.y1 - box.y1)

    def has_below(ax: Axes) -> bool:
        _, r1, c0, c1 = cells[ax]
        return any((r1 + 1, col) in taken for col in range(c0, c1 + 1))

    def most(side: dict[Axes, float], edge: int, at: int, only_above: bool = False) -> float:
        """The largest ``side`` of the panels whose ``cells[ax][edge]`` is ``at``."""
        found = [v for ax, v in side.items() if cells[ax][edge] == at]
        if only_above:  # a panel with none below it (a removed cell) needs no gap there
            found = [v for ax, v in side.items() if cells[ax][edge] == at and has_below(ax)]
        return max([*found, 0.0])

    first_row, last_row, first_col, last_col = 0, 1, 2, 3  # indices into a panel's cells
    gap_w = max(
        [most(right, last_col, k) + most(left, first_col, k + 1) for k in range(cols - 1)] + [0.0]
    )
    gap_h = max(
        [
            most(below, last_row, k, only_above=True) + most(above, first_row, k + 1)
            for k in range(rows - 1)
        ]
        + [0.0]
    )
    head = height - title.get_window_extent(renderer).y0 if title and title.get_text() else 0.0
    foot = max([legend.get_window_extent(renderer).y1 for legend in fig.legends] + [0.0])
    l_px, r_px, *gaps_w = _spread(
        width,
        [pad + most(left, first_col, 0), pad + most(right, last_col, cols - 1)]
        + [gap_w + 2 * pad] * (cols - 1),
        cols,
    )
    t_px, b_px, *gaps_h = _spread(
        height,
        [head + pad + most(above, first_row, 0), foot + pad + most(below, last_row, rows - 1)]
        + [gap_h + 2 * pad] * (rows - 1),
        rows,
    )
    cell_w = (width - l_px - r_px - sum(gaps_w)) / cols
    cell_h = (height - t_px - b_px - sum(gaps_h)) / rows
    return {
        "left": l_px / width,
        "right": 1 - r_px / width,
        "bottom": b_px / height,
        "top": 1 - t_px / height,
        "wspace": gaps_w[0] / cell_w if gaps_w else 0.0,
        "hspace": gaps_h[0] / cell_h if gaps_h else 0.0,
    }


def _fit_grid(fig: Figure, title: Text | None) -> None:
    """Lay the figure's panels (one grid) out without a layout engine: the light ticks
    (:class:`_LightAxis`) drawn, each panel's decorations measured once, the margins and
    gaps set from them (:func:`_grid_params`); again while that moves a panel by a pixel
    or more (its size sets its ticks), at most three times."""
    panels = [ax for ax in fig.axes if ax.get_subplotspec() is not None]
    if not panels:
        return
    canvas = fig.canvas
    assert isinstance(canvas, FigureCanvasAgg)
    renderer = canvas.get_renderer()
    light = _lighten(panels)

    for attempt in range(3):
        states = [one.update() for one in light]
        for one, state in zip(light, states, strict=True):
            if state == "unfit":
                one.give_back()
        light = [one for one, state in zip(light, states, strict=True) if state != "unfit"]
        if attempt and all(state == "same" for state in states):
            break  # the same ticks as measured: the same margins
        before = [ax.bbox.frozen() for ax in panels]
        by_panel: dict[Axes, list[_LightAxis]] = {}
        for one in light:
            by_panel.setdefault(one.ax, []).append(one)
        fig.subplots_adjust(**_grid_params(fig, panels, by_panel, title, renderer))
        moved = max(
            float(np.max(np.abs(b.get_points() - ax.bbox.get_points())))
            for b, ax in zip(before, panels, strict=True)
        )
        if moved < 1.0:
            break
    else:
        for one in light:
            one.update()


_DRAW = {
    "joints": _draw_joints,
    "error": _draw_error,
    "jacobian": _draw_jacobian,
    "effort": _draw_effort,
}


def check_kind(kind: str) -> FigureKind:
    """Return ``kind`` if it names a figure, else raise FigureError listing the known ones."""
    if kind not in FIGURE_KINDS:
        raise FigureError(f"unknown figure kind {kind!r}: use one of {', '.join(FIGURE_KINDS)}")
    return kind  # type: ignore[return-value]


def figure(
    kind: str,
    runs: Sequence[RunSeries],
    *,
    title: str | None = None,
    width_px: int | None = None,
    height_px: int | None = None,
    dpi: int = 100,
) -> Figure:
    """The matplotlib Figure of ``kind`` (not yet saved): see :func:`render`.

    Call it under no lock of your own; drawing to PNG goes through :func:`render`.
    """
    draw = _DRAW[check_kind(kind)]
    if not 1 <= len(runs) <= MAX_COMPARE:
        raise FigureError(f"need 1 … {MAX_COMPARE} runs, got {len(runs)}")
    auto_w, auto_h = figure_size_px(kind, *_shape(runs), n_runs=len(runs))
    width_px = auto_w if width_px is None else width_px
    height_px = auto_h if height_px is None else height_px
    if not (64 <= width_px <= 4096 and 64 <= height_px <= 4096 and 20 <= dpi <= 600):
        raise FigureError("width_px and height_px must be 64 … 4096, dpi 20 … 600")
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi)
    _Canvas(fig)
    draw(fig, runs)
    top = 1 - _PAD_PT / 72 * dpi / height_px
    _fit_grid(fig, fig.suptitle(title or _TITLES[kind], fontsize=11, y=top, va="top"))
    return fig


@contextlib.contextmanager
def _gc_paused() -> Iterator[None]:
    """Python's cyclic garbage collector paused while a figure is built and drawn.

    A 6 × 7 figure makes ~10⁵ objects that live until it is drawn; collected as they are
    made, they are traversed again and again (~130 young and ~10 older collections and a
    full one per figure, ~10 % of its CPU). Paused, they stay young and :func:`render`
    frees them in one young collection after. The collector is process-wide: a figure
    process runs nothing else (but a thread that sleeps until its server is gone); in a
    server that draws in its threads, the other threads' cycles wait for the figure (a
    second at most); renders are serialised by the drawing lock, so pauses never nest
    across threads.
    """
    was = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was:
            gc.enable()


def render(
    kind: str,
    runs: Sequence[RunSeries],
    *,
    title: str | None = None,
    width_px: int | None = None,
    height_px: int | None = None,
    dpi: int = 100,
) -> bytes:
    """Draw figure ``kind`` of one run, or of several runs overlaid, as PNG bytes.

    Args:
        kind: One of FIGURE_KINDS.
        runs: 1 … MAX_COMPARE runs; with more than one, each gets a colour and a legend entry.
        title: Figure title; default: the kind's description.
        width_px: PNG width [px] (exact); None: :func:`figure_size_px` for the runs' m × n.
        height_px: PNG height [px] (exact); None: as for the width.
        dpi: Resolution [px/inch]: sets the size of text and lines relative to the image.

    Raises:
        FigureError: Unknown kind, no runs or more than MAX_COMPARE, or a bad size.
    """
    with _LOCK, _gc_paused():
        fig = figure(kind, runs, title=title, width_px=width_px, height_px=height_px, dpi=dpi)
        canvas = fig.canvas
        assert isinstance(canvas, FigureCanvasAgg)
        canvas.draw()
        rgba = np.asarray(canvas.buffer_rgba())
    del fig, canvas
    gc.collect(0)  # the figure's objects, all young (see _gc_paused): freed in one pass
    opaque = bool((rgba[..., 3] == 255).all())  # the figure's white background: RGB is enough
    image = Image.fromarray(np.ascontiguousarray(rgba[..., :3]) if opaque else rgba)
    buf = io.BytesIO()
    image.save(buf, format="png", compress_level=PNG_COMPRESS_LEVEL, dpi=(dpi, dpi))
    return buf.getvalue()


def run_figure(
    kind: str,
    columns: Sequence[str],
    rows: np.ndarray,
    config: Mapping[str, Any] | BaseModel,
    *,
    title: str | None = None,
    width_px: int | None = None,
    height_px: int | None = None,
    summary: Mapping[str, Any] | None = None,
) -> bytes:
    """PNG of figure ``kind`` of one run from its stored (columns, rows (N, C), config)."""
    series = RunSeries(
        columns=list(columns),
        rows=np.asarray(rows, dtype=np.float64),
        config=config,
        summary=summary,
    )
    return render(kind, [series], title=title, width_px=width_px, height_px=height_px)


def compare_figure(
    kind: str,
    runs: Sequence[RunSeries],
    *,
    title: str | None = None,
    width_px: int | None = None,
    height_px: int | None = None,
) -> bytes:
    """PNG of figure ``kind`` with 2 … MAX_COMPARE runs overlaid, one colour each.

    Raises:
        FigureError: Fewer than two or more than MAX_COMPARE runs, or an unknown kind.
    """
    if len(runs) < 2:
        raise FigureError(f"a comparison needs at least 2 runs, got {len(runs)}")
    return render(kind, runs, title=title, width_px=width_px, height_px=height_px)


__all__ = [
    "FIGURE_KINDS",
    "MAX_COMPARE",
    "MIN_JOINT_SPAN_DEG",
    "PNG_COMPRESS_LEVEL",
    "POINTS_PER_COLUMN",
    "FigureError",
    "FigureKind",
    "RunSeries",
    "check_kind",
    "compare_figure",
    "figure",
    "figure_size_px",
    "render",
    "run_figure",
    "run_label",
    "shown_tick_labels",
]
