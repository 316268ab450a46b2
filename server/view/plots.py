"""Live uPlot plots over simulated time, sized by the run's m features and n joints.

One angle plot per active joint (with its Φ2 range when it has one), the image error of
every feature, ‖Ĵ − J‖ / ‖J‖, Ĵ's entries against J's while there are few of them (m·n ≤
`JAC_PLOT_MAX_ENTRIES`; a larger Ĵ is read in `server.view.jacobian`'s table), diag Φ and τ.
What a refresh sends is bounded: at most `MAX_PLOT_POINTS` points per series (every k-th
cycle, k fixed by the cycle's number so the curves do not shimmer) and at most
`PLOT_BUDGET_BYTES_S` a second (a large layout is refreshed less often).

A joint's angle plot follows the joint's motion as `server.figures`' joint panels do
(`joint_view`): its y range spans at least `MIN_JOINT_SPAN_DEG`, and a limit of the joint's
range is drawn only when it is within `NEAR_LIMIT_SPANS` times that span of the motion; a
far limit is not drawn (its value stays in the legend, marked "far"), so a joint moving a
few degrees in a ±172° range is not a flat line. The replay's plots of a whole stored run
(`server.view.replay`) take their joint views from the same `plot_view` and `plot_axes`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import viser
from viser import uplot

from server.figures import MIN_JOINT_SPAN_DEG, NEAR_LIMIT_SPANS
from server.sim.config import JOINT_NAMES
from server.sim.types import Snapshot
from server.view.jacobian import relative_error

__all__ = [
    "JAC_PLOT_MAX_ENTRIES",
    "MAX_PLOT_POINTS",
    "PLOT_BUDGET_BYTES_S",
    "TICK_SPACE_PX",
    "Y_INCRS",
    "History",
    "JointView",
    "LivePlots",
    "PlotLayout",
    "PlotSpec",
    "far_series",
    "joint_view",
    "plot_axes",
    "plot_series",
    "plot_specs",
    "plot_view",
    "range_label",
    "series_labels",
]

PALETTE = ("#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b", "#17becf")
RANGE_RGB = "#888888"
FEATURE_NAMES = ("u", "v")
JAC_PLOT_MAX_ENTRIES = 4
"""Most entries of Ĵ drawn as curves against J's (2 series each); more: the table only."""
MAX_PLOT_POINTS = 240
"""Most points per series a refresh sends [-] (a plot is ~290 px wide in its panel)."""
PLOT_BUDGET_BYTES_S = 150_000
"""Most plot data a refresh rate may send per second to each browser [bytes/s]."""
COMPACT_JOINTS = 3
"""With more active joints than this, their angle plots are `COMPACT_HEIGHT_PX` high."""
COMPACT_HEIGHT_PX = 130
Y_INCRS: tuple[float, ...] = tuple(
    round(f * 10.0**e, 12) for e in range(-3, 10) for f in (1.0, 2.0, 5.0)
)
"""Tick steps of a linear y axis: none finer than 0.001, the finest uPlot's default label
format shows (3 decimals), so a small span is not labelled "30 30 30 30"."""
TICK_SPACE_PX = 18.0
"""Least distance between y-axis ticks [px] of the live and the replay plots (uPlot's
default: 30)."""
VIEW_HEADROOM = 0.25
"""A joint plot's y range, when it is set anew, reaches this share of the wanted span past
the data on each side, so a moving joint does not make its plot anew at every refresh [-]."""
VIEW_SHRINK = 3.0
"""A joint plot's y range is set anew when it is more than this many times the wanted span."""


def _joint_label(j: int) -> str:
    return JOINT_NAMES[j - 1].upper()


@dataclass(frozen=True)
class PlotLayout:
    """Which columns a snapshot row holds; a new layout rebuilds the plots.

    Attributes:
        joints: active joints, 1-based PA10 numbers.
        n_features: number of image features m.
        ranged: the active joints that have a range for Φ2 (drawn on their plot).
        features: name of each feature ('u' or 'v').
    """

    joints: tuple[int, ...]
    n_features: int
    ranged: tuple[int, ...]
    features: tuple[str, ...] = ()

    @classmethod
    def of(cls, snap: Snapshot) -> PlotLayout:
        """The layout of a snapshot (its features and active joints travel in it)."""
        joints = tuple(int(j) for j in snap.active_joints)
        names = snap.joint_ranges_deg
        ranged = tuple(j for j in joints if JOINT_NAMES[j - 1] in names)
        return cls(joints, len(snap.features), ranged, tuple(snap.features))

    def feature_names(self) -> list[str]:
        """Feature names for labels (u, v; x when unknown)."""
        if len(self.features) == self.n_features:
            return list(self.features)
        return [FEATURE_NAMES[i] if self.n_features == 2 else "x" for i in range(self.n_features)]

    @property
    def n(self) -> int:
        """Number of active joints."""
        return len(self.joints)

    @property
    def width(self) -> int:
        """Number of values in a row (see `row`)."""
        n, m = self.n, self.n_features
        return n + 2 * n + m + 2 * m * n + n + n + 1

    def row(self, snap: Snapshot) -> np.ndarray:
        """One row of plotted values: θ, range lo/hi, e, Ĵ, J, diag Φ, τ, ‖Ĵ−J‖/‖J‖.

        Returns:
            Shape (width,): θ [deg] (n), range (min, max) [deg] per joint (2n, NaN
            when none), e [px] (m), Ĵ [px/deg] (m·n, row-major), true J [px/deg]
            (m·n), diag Φ (n), τ [N·m] (n), ‖Ĵ − J‖_F / ‖J‖_F [-] (1; NaN while Ĵ
            is unknown). See `columns` for the names.
        """
        idx = [j - 1 for j in self.joints]
        lims = np.full((self.n, 2), np.nan)
        for i, j in enumerate(self.joints):
            rng = snap.joint_ranges_deg.get(JOINT_NAMES[j - 1])
            if rng is not None:
                lims[i] = rng
        parts = [
            np.asarray(snap.theta_deg, dtype=float)[idx],
            lims.ravel(),
            np.asarray(snap.e_px, dtype=float),
            np.asarray(snap.jhat, dtype=float).ravel(),
            np.asarray(snap.jtrue, dtype=float).ravel(),
            np.diag(np.asarray(snap.phi, dtype=float)),
            np.asarray(snap.tau_Nm, dtype=float)[idx],
            np.array([relative_error(snap.jhat, snap.jtrue)]),
        ]
        row = np.concatenate(parts)
        if row.shape != (self.width,):
            raise ValueError(f"snapshot does not match the plot layout {self}")
        return row

    def columns(self) -> dict[str, int]:
        """Column name → index in `row` (theta_S2, lo_S2, hi_S2, e_x, Jhat_x_S2, J_x_S2, …,
        Jerr)."""
        n, m = self.n, self.n_features
        names = [_joint_label(j) for j in self.joints]
        feats = self.feature_names()
        cols: list[str] = [f"theta_{a}" for a in names]
        for a in names:
            cols += [f"lo_{a}", f"hi_{a}"]
        cols += [f"e_{f}" for f in feats]
        cols += [f"Jhat_{f}_{a}" for f in feats for a in names]
        cols += [f"J_{f}_{a}" for f in feats for a in names]
        cols += [f"Phi_{a}" for a in names]
        cols += [f"tau_{a}" for a in names]
        cols.append("Jerr")
        assert len(cols) == self.width == n + 2 * n + m + 2 * m * n + 2 * n + 1
        return {c: i for i, c in enumerate(cols)}


class History:
    """The last ``window_s`` of simulated time, one row per distinct snapshot.

    Args:
        window_s: how much simulated time to keep [s].
        max_rows: hard bound on the number of rows (fast runs) [-].
    """

    def __init__(self, window_s: float = 30.0, max_rows: int = 3000) -> None:
        if window_s <= 0:
            raise ValueError(f"window_s: must be > 0, got {window_s}")
        self.window_s = window_s
        self._t: deque[float] = deque(maxlen=max_rows)
        self._rows: deque[np.ndarray] = deque(maxlen=max_rows)
        self.appended = 0
        """Rows added since the last `clear` (numbers every row for `arrays`' decimation)."""

    def __len__(self) -> int:
        return len(self._t)

    def clear(self) -> None:
        """Forget everything."""
        self._t.clear()
        self._rows.clear()
        self.appended = 0

    def append(self, t_s: float, row: np.ndarray) -> bool:
        """Add a row at simulated time ``t_s`` [s]; drop rows older than the window.

        A time equal to the last one is ignored (the same snapshot seen twice); an
        earlier time means a new run: the history restarts.

        Returns:
            True when the row was added.
        """
        if self._t:
            last = self._t[-1]
            if abs(t_s - last) < 1e-9:
                return False
            if t_s < last:
                self.clear()
        self._t.append(float(t_s))
        self._rows.append(np.asarray(row, dtype=float))
        self.appended += 1
        while self._t and self._t[0] < t_s - self.window_s:
            self._t.popleft()
            self._rows.popleft()
        return True

    def arrays(self, width: int, max_points: int | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Times (N,) [s] and rows (N, width); empty arrays when there is no data.

        With ``max_points``, at most that many (and the newest row always): every k-th row
        by the row's own number, so a row kept once stays kept while k is the same.
        """
        if not self._t:
            return np.zeros(0), np.zeros((0, width))
        t = np.fromiter(self._t, dtype=float)
        rows = list(self._rows)
        if max_points is not None and len(rows) > max_points >= 2:
            k = -(-len(rows) // (max_points - 1))  # ceil: leaves room for the newest row
            first = self.appended - len(rows)  # the number of the oldest row held
            keep = [i for i in range(len(rows)) if (first + i) % k == 0]
            if keep[-1] != len(rows) - 1:
                keep.append(len(rows) - 1)
            return t[keep], np.vstack([rows[i] for i in keep])
        return t, np.vstack(rows)


@dataclass(frozen=True)
class PlotSpec:
    """One uPlot: its title, y-axis label, and (column, label, colour, dashed) per series."""

    title: str
    y_label: str
    series: tuple[tuple[str, str, str, bool], ...]
    log_y: bool = False
    joint: int = 0
    """The joint (1-based) of a joint's angle plot; 0 for the other plots."""


def plot_specs(layout: PlotLayout) -> list[PlotSpec]:
    """The plots: an angle plot per active joint (with its range), e, ‖Ĵ−J‖/‖J‖, Ĵ vs J
    (only with at most `JAC_PLOT_MAX_ENTRIES` entries), diag Φ, τ."""
    names = [_joint_label(j) for j in layout.joints]
    feats = layout.feature_names()
    specs: list[PlotSpec] = []
    for i, (j, a) in enumerate(zip(layout.joints, names, strict=True)):
        series: list[tuple[str, str, str, bool]] = [(f"theta_{a}", f"θ {a}", PALETTE[i], False)]
        title = f"{a} angle [deg]"
        if j in layout.ranged:
            series += [
                (f"lo_{a}", f"{a} min", RANGE_RGB, True),
                (f"hi_{a}", f"{a} max", RANGE_RGB, True),
            ]
            title = f"{a} angle and its range [deg]"
        specs.append(PlotSpec(title, "deg", tuple(series), joint=j))
    specs.append(
        PlotSpec(
            "Image error e [px]",
            "px",
            tuple((f"e_{f}", f"e {f}", PALETTE[k], False) for k, f in enumerate(feats)),
        )
    )
    specs.append(
        PlotSpec(
            f"Ĵ's error ‖Ĵ−J‖/‖J‖ ({layout.n_features} × {layout.n}) [-]",
            "-",
            (("Jerr", "‖Ĵ−J‖/‖J‖", PALETTE[0], False),),
        )
    )
    if layout.n_features * layout.n <= JAC_PLOT_MAX_ENTRIES:
        jac: list[tuple[str, str, str, bool]] = []
        for fi, f in enumerate(feats):
            for i, a in enumerate(names):
                color = PALETTE[(fi * len(names) + i) % len(PALETTE)]
                jac.append((f"Jhat_{f}_{a}", f"Ĵ {f},{a}", color, False))
                jac.append((f"J_{f}_{a}", f"J {f},{a}", color, True))
        specs.append(PlotSpec("Ĵ (solid) vs true J (dashed) [px/deg]", "px/deg", tuple(jac)))
    specs.append(
        PlotSpec(
            "diag Φ (log scale) [-]",
            "Φ",
            tuple((f"Phi_{a}", f"Φ {a}", PALETTE[i], False) for i, a in enumerate(names)),
            log_y=True,
        )
    )
    specs.append(
        PlotSpec(
            "Torque τ [N·m]",
            "N·m",
            tuple((f"tau_{a}", f"τ {a}", PALETTE[i], False) for i, a in enumerate(names)),
        )
    )
    return specs


def range_label(label: str, value: float, far: bool = False) -> str:
    """A range line's legend label with its value: ``W1 min`` → ``W1 min 47°``; a limit
    far from the motion (not drawn) → ``S1 min -167° (far)``."""
    if not np.isfinite(value):
        return label
    return f"{label} {value:.4g}°" + (" (far)" if far else "")


@dataclass(frozen=True)
class JointView:
    """What a joint's angle plot shows: its y range and which range limits it draws."""

    lo: float
    hi: float
    near_lo: bool
    near_hi: bool


def joint_view(theta: np.ndarray, r_lo: float, r_hi: float) -> JointView | None:
    """The y range [deg] of a joint's angle plot over ``theta`` [deg] and whether each limit
    of its range (``r_lo``, ``r_hi``; NaN when none) is near enough to be drawn.

    As `server.figures` draws a joint: the span is the motion's, at least
    `MIN_JOINT_SPAN_DEG`, centred on it; a limit within `NEAR_LIMIT_SPANS` spans of the
    motion is in view, a farther one is not; 6 % padding. None without a finite angle.
    """
    data = np.asarray(theta, dtype=float)
    data = data[np.isfinite(data)]
    if not data.size:
        return None
    d_lo, d_hi = float(data.min()), float(data.max())
    span = max(d_hi - d_lo, MIN_JOINT_SPAN_DEG)
    mid = 0.5 * (d_lo + d_hi)
    lo, hi = min(d_lo, mid - 0.5 * span), max(d_hi, mid + 0.5 * span)
    near_lo = bool(np.isfinite(r_lo) and d_lo - r_lo <= NEAR_LIMIT_SPANS * span)
    near_hi = bool(np.isfinite(r_hi) and r_hi - d_hi <= NEAR_LIMIT_SPANS * span)
    if near_lo:
        lo = min(lo, r_lo)
    if near_hi:
        hi = max(hi, r_hi)
    pad = 0.06 * (hi - lo)
    return JointView(lo - pad, hi + pad, near_lo, near_hi)


def series_labels(
    spec: PlotSpec,
    cols: dict[str, int],
    row: np.ndarray | None,
    view: JointView | None = None,
) -> list[str]:
    """The legend labels of a plot's series, the range lines with their values from ``row``
    (marked far when ``view`` does not draw them)."""
    labels = []
    for col, label, _, _ in spec.series:
        if row is not None and col.startswith(("lo_", "hi_")):
            far = view is not None and not (view.near_lo if col[:3] == "lo_" else view.near_hi)
            label = range_label(label, float(row[cols[col]]), far)
        labels.append(label)
    return labels


def plot_view(spec: PlotSpec, series: Sequence[np.ndarray]) -> JointView | None:
    """The view of a joint's angle plot over its ``series`` (θ, then its range's min and
    max lines when it has one; their last values are the range in force): `joint_view`.
    None for the other plots and without a finite angle."""
    if not spec.joint or not len(series) or not len(series[0]):
        return None
    ranged = len(series) == 3  # θ, min, max
    r_lo, r_hi = (float(s[-1]) for s in series[1:]) if ranged else (np.nan, np.nan)
    return joint_view(series[0], r_lo, r_hi)


def far_series(spec: PlotSpec, view: JointView | None) -> list[int]:
    """Which series of a ranged joint plot (1: min, 2: max) ``view`` does not draw."""
    if view is None or len(spec.series) != 3:
        return []
    return [s_i for s_i, near in ((1, view.near_lo), (2, view.near_hi)) if not near]


def plot_axes(
    spec: PlotSpec, tick_space_px: float, y_range: tuple[float, float] | None
) -> tuple[dict[str, uplot.Scale], tuple[uplot.Axis, uplot.Axis]]:
    """A plot's scales and axes: t on x; a log y for Φ, else a linear y with the ticks of
    `Y_INCRS` and, given ``y_range`` (a joint's angle plot), that fixed range."""
    scales: dict[str, uplot.Scale] = {"x": uplot.Scale(time=False, auto=True)}
    y_axis = uplot.Axis(label=spec.y_label, space=tick_space_px)
    if spec.log_y:
        scales["y"] = uplot.Scale(distr=3, log=10)
    else:
        y_axis["incrs"] = Y_INCRS
        if y_range is not None:
            scales["y"] = uplot.Scale(auto=True, range=y_range)
    return scales, (uplot.Axis(label="t [s]"), y_axis)


def plot_series(spec: PlotSpec, labels: Sequence[str] | None = None) -> list[uplot.Series]:
    """A plot's uPlot series: t, then one per series of ``spec`` (dashed where it says)."""
    out: list[uplot.Series] = [uplot.Series(label="t [s]")]
    names = labels if labels is not None else [label for _, label, _, _ in spec.series]
    for (_, _, color, dashed), label in zip(spec.series, names, strict=True):
        s = uplot.Series(label=label, stroke=color, width=1.5)
        if dashed:
            s["dash"] = (6.0, 4.0)
        out.append(s)
    return out


def _no_data(n_series: int) -> tuple[np.ndarray, ...]:
    """What an empty plot is sent: one point at t = 0 with no value in any series.

    Never zero-length arrays: viser's uPlot keeps its x range relative to the data's span
    (xMax − xMin), and a plot shown with no point at all gets the span −inf and a NaN x
    range it never leaves, so nothing it receives afterwards is drawn. With one point the
    span is 0, which it skips.
    """
    return (np.zeros(1), *(np.full(1, np.nan) for _ in range(n_series)))


class LivePlots:
    """The plots in a GUI container, rebuilt when the layout changes, refreshed from a History.

    Args:
        gui: the server's GUI API.
        container: the folder or tab that holds the plots.
        height_px: height of each plot [px].
        tick_space_px: least distance between y-axis ticks [px] (uPlot's default: 30).
    """

    def __init__(
        self,
        gui: viser.GuiApi,
        container: viser.GuiFolderHandle | viser.GuiTabHandle,
        *,
        height_px: int = 200,
        tick_space_px: float = TICK_SPACE_PX,
    ) -> None:
        self._gui = gui
        self._container = container
        self._height_px = height_px
        self._tick_space_px = tick_space_px
        self.layout: PlotLayout | None = None
        self._handles: list[tuple[viser.GuiUplotHandle, list[int]]] = []
        self._specs: list[PlotSpec] = []
        self._labels: list[list[str]] = []
        self._y: list[tuple[float, float] | None] = []
        """Each plot's fixed y range [lo, hi] (a joint's angle plot with data), else None."""
        self.last_bytes = 0
        """Plot data the last refresh sent [bytes]."""
        self.bytes_sent = 0
        """Plot data sent so far [bytes] (to each browser)."""

    def ensure(self, layout: PlotLayout) -> bool:
        """Build the plots for ``layout`` unless they exist; return True if rebuilt."""
        if layout == self.layout:
            return False
        for handle, _ in self._handles:
            handle.remove()
        self._handles = []
        self._specs = plot_specs(layout)
        self._labels = [series_labels(spec, {}, None) for spec in self._specs]
        self._y = [None] * len(self._specs)
        self.layout = layout  # before the plots are made: their heights depend on it
        self.last_bytes = 0
        cols = layout.columns()
        for k, spec in enumerate(self._specs):
            handle = self._make(spec, _no_data(len(spec.series)), self._labels[k], None, None)
            self._handles.append((handle, [cols[c] for c, _, _, _ in spec.series]))
        return True

    def height_of(self, spec: PlotSpec) -> int:
        """A plot's height [px]: a joint's angle plot is compact when there are many joints."""
        many = self.layout is not None and self.layout.n > COMPACT_JOINTS
        if spec.joint and many:
            return min(self._height_px, COMPACT_HEIGHT_PX)
        return self._height_px

    def rate_hz(self, wanted_hz: float) -> float:
        """The refresh rate that keeps to `PLOT_BUDGET_BYTES_S` (at most ``wanted_hz``, at
        least 1 Hz) given what the last refresh sent [Hz]."""
        if self.last_bytes <= 0:
            return wanted_hz
        return max(1.0, min(wanted_hz, PLOT_BUDGET_BYTES_S / self.last_bytes))

    def _make(
        self,
        spec: PlotSpec,
        data: tuple[np.ndarray, ...],
        labels: Sequence[str],
        order: float | None,
        y_range: tuple[float, float] | None,
    ) -> viser.GuiUplotHandle:
        scales, axes = plot_axes(spec, self._tick_space_px, y_range)
        with self._container:
            return self._gui.add_uplot(
                data,
                tuple(plot_series(spec, labels)),
                title=spec.title,
                scales=scales,
                axes=axes,
                legend=uplot.Legend(show=True),
                height=self.height_of(spec),
                order=order,
            )

    def update(self, history: History) -> None:
        """Send the history's data (at most `MAX_PLOT_POINTS` per series) to every plot.

        A joint's angle plot gets its y range from `joint_view` (set anew only when the
        motion leaves it or it is `VIEW_SHRINK` times too wide) and its far range lines as
        NaN (not drawn).
        """
        if self.layout is None:
            return
        t, rows = history.arrays(self.layout.width, MAX_PLOT_POINTS)
        self.last_bytes = 8 * t.size * sum(len(idx) + 1 for _, idx in self._handles)
        self.bytes_sent += self.last_bytes
        cols = self.layout.columns()
        last = rows[-1] if len(rows) else None
        for k, (handle, idx) in enumerate(self._handles):
            spec = self._specs[k]
            view = None
            if len(t):
                series = [np.ascontiguousarray(rows[:, i]) for i in idx]
                view = plot_view(spec, series)
                for s_i in far_series(spec, view):  # far: not drawn (its value is in the legend)
                    series[s_i] = np.full(len(t), np.nan)
                data: tuple[np.ndarray, ...] = (t, *series)
            else:
                data = _no_data(len(idx))
            labels = series_labels(spec, cols, last, view)
            y_range = self._y_range(self._y[k], view)
            if labels != self._labels[k] or y_range != self._y[k]:
                # a range line's value or nearness (changed live, or first seen) or the y
                # range: made anew in its place, since a browser that sees a plot's series
                # change stops drawing every plot (viser 1.1), so `series` is never assigned
                self._labels[k] = labels
                self._y[k] = y_range
                order = handle.order
                handle.remove()
                self._handles[k] = (self._make(spec, data, labels, order, y_range), idx)
                continue
            handle.data = data

    @staticmethod
    def _y_range(
        shown: tuple[float, float] | None, view: JointView | None
    ) -> tuple[float, float] | None:
        """The y range a joint plot keeps (``shown``) or is made anew with, for ``view``."""
        if view is None:
            return shown
        span = view.hi - view.lo
        if shown is not None:
            lo, hi = shown
            if lo <= view.lo and view.hi <= hi and hi - lo <= VIEW_SHRINK * span:
                return shown
        return (view.lo - VIEW_HEADROOM * span, view.hi + VIEW_HEADROOM * span)
