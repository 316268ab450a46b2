"""PNG figures of runs (joint angles, image error, Ĵ vs true) drawn with matplotlib's Agg.

Everything is computed from what :class:`server.store.RunStore` keeps for a run:
its sample ``columns`` (see :func:`server.sim.columns.sample_columns`), ``rows``
(N, C) and ``config`` (the stored JSON dict, or a :class:`RunConfig`). Only the
object-oriented API is used (a fresh :class:`~matplotlib.figure.Figure` per call,
never ``pyplot``), and drawing is serialised by a lock, so the functions are safe
to call from the server's worker threads.
"""

from __future__ import annotations

import io
import threading
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.lines import Line2D
from pydantic import BaseModel

from server.sim.columns import SampleTable
from server.sim.config import JOINT_NAMES

FigureKind = Literal["joints", "error", "jacobian"]
FIGURE_KINDS: tuple[str, ...] = get_args(FigureKind)
"""Known figure kinds: ``joints`` (θ of the active joints with their ranges shaded),
``error`` (x, x_d and e per feature), ``jacobian`` (Ĵ vs the true image Jacobian)."""

MAX_POINTS = 4000
"""Longest line drawn per series; longer runs are decimated by a stride [samples]."""

MAX_COMPARE = 8
"""Most runs one comparison figure overlays."""

MIN_JOINT_SPAN_DEG = 2.0
"""Smallest y span of a joint-angle axis [deg]: a joint that hardly moves is drawn flat
(centred in at least this span), not autoscaled until µ-degree noise looks like motion."""

_TITLES = {
    "joints": "Joint angles θ of the active joints [deg]",
    "error": "Image feature x, target x_d and error e = x − x_d [px]",
    "jacobian": "Estimated Ĵ vs true image Jacobian J [px/deg]",
}
_COLORS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2", "#17becf")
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
    """

    columns: Sequence[str]
    rows: np.ndarray
    config: Mapping[str, Any] | BaseModel
    label: str = ""

    def config_dict(self) -> dict[str, Any]:
        """The configuration as a plain dict."""
        if isinstance(self.config, BaseModel):
            return self.config.model_dump(mode="json")
        return dict(self.config)

    def table(self) -> SampleTable:
        """The rows, read by column name."""
        return SampleTable(self.columns, self.rows)

    def column(self, name: str) -> np.ndarray | None:
        """Column ``name``, strided to at most MAX_POINTS values (shape (≤N,)), or None."""
        if self.rows.ndim != 2 or self.rows.shape[0] == 0 or name not in self.columns:
            return None
        step = max(1, -(-self.rows.shape[0] // MAX_POINTS))
        return self.table()[name][::step]

    def active_joints(self) -> list[int]:
        """Active joints (1-based), from the ``u_{j}_deg`` columns, else from the config."""
        found = list(self.table().active_joints)
        return found or [int(j) for j in self.config_dict().get("active_joints", [])]

    def n_features(self) -> int:
        """Number of image features, from the ``e_{i}_px`` columns, else from the config."""
        return self.table().m or len(self.config_dict().get("features", []))

    def feature_name(self, i: int) -> str:
        """Name ('u' or 'v') of feature i (1-based), or ``f{i}`` when unknown."""
        features = self.config_dict().get("features") or []
        return str(features[i - 1]) if 0 < i <= len(features) else f"f{i}"

    def joint_range_deg(self, joint: int) -> tuple[float, float] | None:
        """(min, max) of joint ``joint`` (1-based) used by Φ2 [deg], or None."""
        ranges = self.config_dict().get("joint_ranges_deg") or {}
        value = ranges.get(JOINT_NAMES[joint - 1])
        return (float(value[0]), float(value[1])) if value is not None else None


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


def _draw_joints(fig: Figure, runs: Sequence[RunSeries]) -> None:
    joints = _union([r.active_joints() for r in runs]) or [1]
    axes = fig.subplots(len(joints), 1, sharex=True, squeeze=False)[:, 0]
    single = len(runs) == 1
    for ax, j in zip(axes, joints, strict=True):
        shaded: set[tuple[float, float]] = set()
        any_data = False
        for idx, run in enumerate(runs):
            color = _COLORS[idx % len(_COLORS)]
            rng = run.joint_range_deg(j) if j in run.active_joints() else None
            if rng is not None and rng not in shaded:
                shaded.add(rng)
                ax.axhspan(
                    *rng,
                    color=_RANGE_COLOR,
                    alpha=0.15,
                    lw=0,
                    label=f"range {rng[0]:g}–{rng[1]:g} deg",
                )
            t, theta = run.column("t_s"), run.column(f"theta_{j}_deg")
            if t is None or theta is None:
                continue
            any_data = True
            ax.plot(t, theta, color=color, lw=_width(idx, len(runs)))
        if not any_data:
            _no_data(ax)
        else:
            _ensure_span(ax, MIN_JOINT_SPAN_DEG)
        ax.set_ylabel(f"{_joint_label(j)}\nθ [deg]")
        ax.ticklabel_format(axis="y", useOffset=False)
        ax.grid(True, alpha=0.3)
        if shaded:
            ax.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    if not single:
        _run_legend(fig, runs)


def _draw_error(fig: Figure, runs: Sequence[RunSeries]) -> None:
    n_feat = max([r.n_features() for r in runs] + [1])
    axes = fig.subplots(2 * n_feat, 1, sharex=True, squeeze=False)[:, 0]
    single = len(runs) == 1
    for i in range(1, n_feat + 1):
        ax_x, ax_e = axes[2 * i - 2], axes[2 * i - 1]
        name = runs[0].feature_name(i)
        any_data = False
        for idx, run in enumerate(runs):
            color = _COLORS[idx % len(_COLORS)]
            t = run.column("t_s")
            x, xd, e = (run.column(f"{p}_{i}_px") for p in ("x", "xd", "e"))
            if t is None or x is None or xd is None or e is None:
                continue
            any_data = True
            lw = _width(idx, len(runs))
            ax_x.plot(t, x, color=color, lw=lw, label="x (measured)" if single else None)
            ax_x.plot(
                t,
                xd,
                color=color if not single else "#555555",
                lw=1.0,
                ls="--",
                label="x_d (target)" if single else None,
            )
            ax_e.plot(t, e, color=color, lw=lw)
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
        ax_x.set_ylabel(f"{name} [px]")
        ax_e.set_ylabel(f"e_{name} [px]")
        if any_data and single:
            ax_x.legend(loc="best", fontsize="small")
            ax_e.legend(loc="best", fontsize="small")
    axes[-1].set_xlabel("t [s]")
    if not single:
        _run_legend(fig, runs, extra=[("x_d (target)", "--")])


def _draw_jacobian(fig: Figure, runs: Sequence[RunSeries]) -> None:
    joints = _union([r.active_joints() for r in runs]) or [1]
    n_feat = max([r.n_features() for r in runs] + [1])
    axes = fig.subplots(n_feat, len(joints), sharex=True, squeeze=False)
    single = len(runs) == 1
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
                ax.plot(t, jhat, color=color, lw=lw, label="Ĵ (estimate)" if single else None)
                if jtrue is not None:
                    ax.plot(
                        t,
                        jtrue,
                        color="#555555" if single else color,
                        lw=1.0,
                        ls="--",
                        label="J (true)" if single else None,
                    )
            if not any_data:
                _no_data(ax)
            ax.set_title(f"∂{runs[0].feature_name(i)}/∂θ {JOINT_NAMES[j - 1].upper()}", fontsize=10)
            ax.set_ylabel("[px/deg]")
            ax.grid(True, alpha=0.3)
            if single and any_data and i == 1 and col == 0:
                ax.legend(loc="best", fontsize="small")
            if i == n_feat:
                ax.set_xlabel("t [s]")
    if not single:
        _run_legend(fig, runs, extra=[("Ĵ (estimate)", "-"), ("J (true)", "--")])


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
        ncol=min(len(handles), 5),
        fontsize="small",
        frameon=False,
    )


_DRAW = {"joints": _draw_joints, "error": _draw_error, "jacobian": _draw_jacobian}


def check_kind(kind: str) -> FigureKind:
    """Return ``kind`` if it names a figure, else raise FigureError listing the known ones."""
    if kind not in FIGURE_KINDS:
        raise FigureError(f"unknown figure kind {kind!r}: use one of {', '.join(FIGURE_KINDS)}")
    return kind  # type: ignore[return-value]


def render(
    kind: str,
    runs: Sequence[RunSeries],
    *,
    title: str | None = None,
    width_px: int = 960,
    height_px: int = 540,
    dpi: int = 100,
) -> bytes:
    """Draw figure ``kind`` of one run, or of several runs overlaid, as PNG bytes.

    Args:
        kind: One of FIGURE_KINDS.
        runs: 1 … MAX_COMPARE runs; with more than one, each gets a colour and a legend entry.
        title: Figure title; default: the kind's description.
        width_px: PNG width [px] (exact).
        height_px: PNG height [px] (exact).
        dpi: Resolution [px/inch]: sets the size of text and lines relative to the image.

    Raises:
        FigureError: Unknown kind, no runs or more than MAX_COMPARE, or a bad size.
    """
    draw = _DRAW[check_kind(kind)]
    if not 1 <= len(runs) <= MAX_COMPARE:
        raise FigureError(f"need 1 … {MAX_COMPARE} runs, got {len(runs)}")
    if not (64 <= width_px <= 4096 and 64 <= height_px <= 4096 and 20 <= dpi <= 600):
        raise FigureError("width_px and height_px must be 64 … 4096, dpi 20 … 600")
    with _LOCK:
        fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, layout="constrained")
        FigureCanvasAgg(fig)
        draw(fig, runs)
        fig.suptitle(title or _TITLES[kind], fontsize=11)
        if len(runs) > 1:
            fig.get_layout_engine().set(rect=(0, 0.07, 1, 0.93))  # type: ignore[call-arg, union-attr]
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def run_figure(
    kind: str,
    columns: Sequence[str],
    rows: np.ndarray,
    config: Mapping[str, Any] | BaseModel,
    *,
    title: str | None = None,
    width_px: int = 960,
    height_px: int = 540,
) -> bytes:
    """PNG of figure ``kind`` of one run from its stored (columns, rows (N, C), config)."""
    series = RunSeries(
        columns=list(columns), rows=np.asarray(rows, dtype=np.float64), config=config
    )
    return render(kind, [series], title=title, width_px=width_px, height_px=height_px)


def compare_figure(
    kind: str,
    runs: Sequence[RunSeries],
    *,
    title: str | None = None,
    width_px: int = 960,
    height_px: int = 540,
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
    "MAX_POINTS",
    "MIN_JOINT_SPAN_DEG",
    "FigureError",
    "FigureKind",
    "RunSeries",
    "check_kind",
    "compare_figure",
    "render",
    "run_figure",
]
