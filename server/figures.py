"""PNG figures of runs (joint angles, image error, Ĵ vs true, motion share and torque) drawn
with matplotlib's Agg, sized by the runs' features m × active joints n.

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
from matplotlib.ticker import MaxNLocator
from pydantic import BaseModel

from server.sim.columns import SampleTable
from server.sim.config import JOINT_NAMES

FigureKind = Literal["joints", "error", "jacobian", "effort"]
FIGURE_KINDS: tuple[str, ...] = get_args(FigureKind)
"""Known figure kinds: ``joints`` (θ of every active joint with its range), ``error``
(x, x_d and e per feature), ``jacobian`` (Ĵ vs the true image Jacobian, one panel per
entry: an m × n grid), ``effort`` (each active joint's share of the motion and its torque)."""

MAX_POINTS = 4000
"""Longest line drawn per series; longer runs are decimated by a stride [samples]."""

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
    """

    columns: Sequence[str]
    rows: np.ndarray
    config: Mapping[str, Any] | BaseModel
    label: str = ""
    summary: Mapping[str, Any] | None = None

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

    def full_column(self, name: str) -> np.ndarray | None:
        """Column ``name`` with every row (shape (N,)), or None."""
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
            u = self.full_column(f"u_{j}_deg")
            moves[j] = float(np.nansum(np.abs(u))) if u is not None else 0.0
        total = sum(moves.values())
        return {j: (v / total if total > 0 else None) for j, v in moves.items()}

    def torque_Nm(self) -> dict[int, tuple[float, float] | None]:
        """(RMS, peak |τ|) of each active joint over the run [N·m], None without samples."""
        out: dict[int, tuple[float, float] | None] = {}
        for j in self.active_joints():
            tau = self.full_column(f"tau_{j}_Nm")
            finite = tau[np.isfinite(tau)] if tau is not None else np.empty(0)
            out[j] = (
                (float(np.sqrt(np.mean(finite**2))), float(np.abs(finite).max()))
                if finite.size
                else None
            )
        return out


def _finite(value: Any) -> float | None:
    try:
        v = float(value)
    except (TypeError, ValueError):
        return None
    return v if np.isfinite(v) else None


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
    """``count`` axes in a rows × cols grid sharing x; unused cells removed, and the
    panel above a removed one shows the x axis."""
    axes = fig.subplots(rows, cols, sharex=True, squeeze=False)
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
            ax.plot(t, theta, color=color, lw=_width(idx, len(runs)))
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


def _draw_error(fig: Figure, runs: Sequence[RunSeries]) -> None:
    n_feat = max([r.n_features() for r in runs] + [1])
    axes = fig.subplots(n_feat, 2, sharex=True, squeeze=False)
    single = len(runs) == 1
    for i in range(1, n_feat + 1):
        ax_x, ax_e = axes[i - 1, 0], axes[i - 1, 1]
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
    axes = fig.subplots(n_feat, len(joints), sharex=True, squeeze=False)
    single = len(runs) == 1
    big = n_feat * len(joints) > 4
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
            feature = runs[0].feature_name(i)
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
            loc="outside lower center",
            ncol=2,
            fontsize="small",
            frameon=False,
        )


def _bars(
    ax: Axes,
    joints: Sequence[int],
    values: Sequence[Sequence[float]],
    labels: Sequence[str],
    colors: Sequence[str],
) -> None:
    """Grouped bars: one group per joint, one bar per series (NaN: no bar)."""
    x = np.arange(len(joints), dtype=float)
    k = max(1, len(values))
    width = 0.8 / k
    for idx, (vals, label, color) in enumerate(zip(values, labels, colors, strict=True)):
        ax.bar(x - 0.4 + width * (idx + 0.5), vals, width, color=color, label=label)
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
        _bars(share_ax, joints, shares, ["Σ|u| share"], ["#1f77b4"])
        _bars(tau_ax, joints, [rms[0], peak[0]], ["RMS τ", "peak |τ|"], ["#ff7f0e", "#8c564b"])
        tau_ax.legend(loc="best", fontsize="x-small")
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
    for j in joints:
        color = _JOINT_COLORS[(j - 1) % len(_JOINT_COLORS)]
        u, tau_t = run.full_column(f"u_{j}_deg"), run.column(f"tau_{j}_Nm")
        full_t = run.full_column("t_s")
        if full_t is not None and u is not None:
            motion_ax.plot(
                full_t,
                np.cumsum(np.nan_to_num(np.abs(u))),
                color=color,
                label=JOINT_NAMES[j - 1].upper(),
            )
        if t is not None and tau_t is not None:
            tau_t_ax.plot(t, tau_t, color=color, lw=1.0, label=JOINT_NAMES[j - 1].upper())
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
    fig = Figure(figsize=(width_px / dpi, height_px / dpi), dpi=dpi, layout="constrained")
    FigureCanvasAgg(fig)
    draw(fig, runs)
    fig.suptitle(title or _TITLES[kind], fontsize=11)
    if len(runs) > 1:  # room for the runs' legend below the panels
        bottom = min(0.25, 45.0 / height_px + 0.01 * len(runs))
        fig.get_layout_engine().set(rect=(0, bottom, 1, 1 - bottom))  # type: ignore[call-arg, union-attr]
    return fig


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
    with _LOCK:
        fig = figure(kind, runs, title=title, width_px=width_px, height_px=height_px, dpi=dpi)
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
    "MAX_POINTS",
    "MIN_JOINT_SPAN_DEG",
    "FigureError",
    "FigureKind",
    "RunSeries",
    "check_kind",
    "compare_figure",
    "figure",
    "figure_size_px",
    "render",
    "run_figure",
]
