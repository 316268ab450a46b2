"""The reproduction's figures (matplotlib, Agg; no pyplot state, safe in any thread)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from matplotlib.axes import Axes
from matplotlib.figure import Figure

from server.reproduce.experiment import CASES, PAPER_J0, RunOutcome
from server.sim.columns import SampleTable

FIGURES: dict[str, str] = {
    "fig2_joint2.png": "Joint 2 (S2) angle [deg] against time [s], the three cases (paper Fig. 2)",
    "fig3_joint6.png": "Joint 6 (W1) angle [deg] against time [s], the three cases, W1 range "
    "47–53° shaded (paper Fig. 3)",
    "fig_j0_dependence.png": "How the sharing depends on Ĵ(0): CASE 1 vs CASE 2",
    "fig_jacobian.png": "Estimated Ĵ against the true J [px/deg] over time, per case",
}
"""File name → caption of every figure."""

COLORS = {"case1": "tab:blue", "case2": "tab:orange", "case3": "tab:green"}
JOINT_COLORS = ("tab:purple", "tab:brown")
J0_STYLES = ("-", "--", ":")
DPI = 130


@dataclass(frozen=True)
class Series:
    """The time series a figure needs from one run."""

    key: str
    case: str
    J0: tuple[float, ...]
    t_s: np.ndarray
    target_px: np.ndarray
    theta2_deg: np.ndarray
    theta6_deg: np.ndarray
    jhat: np.ndarray
    jtrue: np.ndarray
    range_deg: tuple[float, float] | None

    @classmethod
    def of(cls, outcome: RunOutcome) -> Series:
        """Extract the series of one finished run."""
        s = SampleTable(outcome.result.columns, outcome.result.rows)
        cfg = outcome.spec.config
        xd = s["xd_1_px"]
        rng = cfg.joint_ranges_deg.get("w1")
        return cls(
            key=outcome.spec.key,
            case=outcome.spec.case,
            J0=outcome.spec.J0,
            t_s=s["t_s"],
            target_px=xd - xd[0] if xd.size else xd,
            theta2_deg=s["theta_2_deg"],
            theta6_deg=s["theta_6_deg"],
            jhat=s.block(["Jhat_1_2", "Jhat_1_6"]),
            jtrue=s.block(["Jtrue_1_2", "Jtrue_1_6"]),
            range_deg=(float(rng[0]), float(rng[1])) if rng else None,
        )


def _paper_runs(series: Sequence[Series]) -> list[Series]:
    return [s for s in series if s.J0 == PAPER_J0 and s.case in CASES]


def _new(
    nrows: int,
    ncols: int,
    size: tuple[float, float],
    *,
    sharex: bool = False,
    height_ratios: Sequence[float] | None = None,
    width_ratios: Sequence[float] | None = None,
) -> tuple[Figure, list[Axes]]:
    fig = Figure(figsize=size, dpi=DPI, layout="constrained")
    axes = fig.subplots(
        nrows,
        ncols,
        squeeze=False,
        sharex=sharex,
        height_ratios=height_ratios,
        width_ratios=width_ratios,
    )
    return fig, [a for row in axes for a in row]


def _target_panel(ax: Axes, s: Series) -> None:
    ax.step(s.t_s, s.target_px, where="post", color="black", lw=1.2)
    ax.set_ylabel("target\nx_d − x(0) [px]")
    ax.grid(alpha=0.3)
    ax.tick_params(labelbottom=False)


def joint_figure(series: Sequence[Series], joint: int, path: Path) -> Path:
    """Joint ``joint`` (2 or 6) angle [deg] vs time [s] for the three paper cases."""
    runs = _paper_runs(series)
    fig, (top, ax) = _new(2, 1, (8.0, 5.2), sharex=True, height_ratios=[1, 3])
    if runs:
        _target_panel(top, runs[0])
    for s in runs:
        y = s.theta2_deg if joint == 2 else s.theta6_deg
        ax.plot(s.t_s, y, color=COLORS[s.case], lw=1.6, label=CASES[s.case])
    name = "S2" if joint == 2 else "W1"
    if joint == 6 and runs and runs[0].range_deg is not None:
        lo, hi = runs[0].range_deg
        ax.axhspan(lo, hi, color="0.85", zorder=0, label=f"W1 range {lo:g}–{hi:g}° (Φ2)")
        for v in (lo, hi):
            ax.axhline(v, color="0.4", lw=0.8, ls="--", zorder=1)
    ax.set_xlabel("time t [s]")
    ax.set_ylabel(f"joint {joint} ({name}) angle θ{joint} [deg]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=9)
    fig.suptitle(
        f"Joint {joint} ({name}), Ĵ(0) = [−10, −1] px/deg — cf. the paper's Fig. "
        f"{2 if joint == 2 else 3}"
    )
    fig.savefig(path)
    return path


def _share_bars(ax: Axes, series: Sequence[Series], shares: dict[str, float | None]) -> None:
    """Stacked S2 / W1 shares per (case, Ĵ(0)) for CASE 1 and CASE 2."""
    j0s = sorted({s.J0 for s in series if s.case in ("case1", "case2")}, key=lambda j: -j[0])
    labels, s2, w1 = [], [], []
    for case in ("case1", "case2"):
        for j0 in j0s:
            key = next((s.key for s in series if s.case == case and j0 == s.J0), None)
            v = shares.get(key) if key is not None else None
            labels.append(f"{case[-1]}: [{j0[0]:g}, {j0[1]:g}]")
            s2.append(v if v is not None else np.nan)
            w1.append(1.0 - v if v is not None else np.nan)
    x = np.arange(len(labels), dtype=float)
    x[len(j0s) :] += 0.6  # a gap between the cases
    r2 = ax.bar(x, s2, 0.7, color=JOINT_COLORS[0], label="S2 (joint 2)")
    rw = ax.bar(x, w1, 0.7, bottom=s2, color=JOINT_COLORS[1], label="W1 (joint 6)")
    for bars, values in ((r2, s2), (rw, w1)):  # each share written in its bar, if it fits
        ax.bar_label(
            bars,
            labels=[f"{v:.2f}" if v > 0.04 else "" for v in values],
            label_type="center",
            color="white",
            fontsize=8,
        )
    ax.set_xticks(x, [lab.split(": ")[1] for lab in labels], fontsize=8)
    for i, case in enumerate(("case1", "case2")):
        mid = float(np.mean(x[i * len(j0s) : (i + 1) * len(j0s)]))
        ax.text(mid, 1.04, CASES[case], ha="center", va="bottom", fontsize=9)
    ax.set_xlabel("Ĵ(0) = [Ĵ_S2, Ĵ_W1] [px/deg]")
    ax.set_ylabel("share of Σ|Δθ| [-]")
    ax.set_ylim(0, 1.16)
    ax.legend(loc="upper center", bbox_to_anchor=(0.5, -0.16), ncols=2, fontsize=8)
    ax.set_title("(a) task sharing against Ĵ(0)", pad=18)


def _j_plane(ax: Axes, series: Sequence[Series]) -> None:
    """Ĵ's path in the (Ĵ_S2, Ĵ_W1) plane from each Ĵ(0), with the rays of Ĵ(0)."""
    j0s = sorted({s.J0 for s in series if s.case in ("case1", "case2")}, key=lambda j: -j[0])
    for i, j0 in enumerate(j0s):
        ls = J0_STYLES[i % len(J0_STYLES)]
        ray = np.array(j0) / np.linalg.norm(j0) * 14.0
        ax.plot([0, ray[0]], [0, ray[1]], color="0.6", lw=0.9, ls="-", zorder=0)
        for case in ("case1", "case2"):
            for s in series:
                if s.case == case and j0 == s.J0:
                    ax.plot(s.jhat[:, 0], s.jhat[:, 1], color=COLORS[case], ls=ls, lw=1.8)
                    ax.plot(*s.jhat[-1], "o", color=COLORS[case], ms=5)
        ax.plot(*j0, "s", color="black", ms=6, mfc="white")
    truth = next((s.jtrue for s in series if s.key == "case1"), None)
    if truth is not None and truth.size:
        ax.plot(*truth[0], "*", color="crimson", ms=13, label="true J at home")
    ax.plot([], [], "s", color="black", mfc="white", label="Ĵ(0)")
    ax.plot([], [], "o", color="0.3", label="final Ĵ")
    ax.plot([], [], color="0.6", lw=0.9, label="ray of Ĵ(0)")
    for case in ("case1", "case2"):
        ax.plot([], [], color=COLORS[case], label=f"Ĵ path, {CASES[case]}")
    ax.set_xlim(-13, 0.5)
    ax.set_ylim(-13, 0.5)
    ax.set_aspect("equal")
    ax.set_xlabel("Ĵ_S2 [px/deg]")
    ax.set_ylabel("Ĵ_W1 [px/deg]")
    ax.grid(alpha=0.3)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("(b) Ĵ paths: CASE 1 stays on the ray of Ĵ(0)")


def j0_figure(series: Sequence[Series], shares: dict[str, float | None], path: Path) -> Path:
    """Shares per Ĵ(0) for CASE 1 vs CASE 2, and Ĵ's path in the (Ĵ_S2, Ĵ_W1) plane.

    Args:
        shares: run key → S2 share of Σ|u| [-] (W1's is 1 − S2).
    """
    fig, (bars, plane) = _new(1, 2, (11.0, 5.2), width_ratios=[1, 1.1])
    _share_bars(bars, series, shares)
    _j_plane(plane, series)
    fig.suptitle("Dependence on Ĵ(0): CASE 1 shares as Ĵ(0) says, CASE 2 gives W1 the task")
    fig.savefig(path)
    return path


def jacobian_figure(series: Sequence[Series], path: Path) -> Path:
    """Ĵ (solid) and the true J (dashed) [px/deg] against time [s], one panel per case."""
    runs = _paper_runs(series)
    fig, axes = _new(len(runs) or 1, 1, (8.0, 2.5 * max(1, len(runs)) + 0.6), sharex=True)
    for ax, s in zip(axes, runs, strict=False):
        for col, (name, color) in enumerate(zip(("S2", "W1"), JOINT_COLORS, strict=True)):
            ax.plot(s.t_s, s.jhat[:, col], color=color, lw=1.6, label=f"Ĵ_{name} estimated")
            ax.plot(s.t_s, s.jtrue[:, col], color=color, lw=1.2, ls="--", label=f"J_{name} true")
        ax.set_ylabel("[px/deg]")
        ax.set_title(CASES[s.case], fontsize=10, loc="left")
        ax.grid(alpha=0.3)
    if runs:
        handles, labels = axes[0].get_legend_handles_labels()
        fig.legend(handles, labels, loc="outside lower center", ncols=4, fontsize=9)
    axes[-1].set_xlabel("time t [s]")
    fig.suptitle(
        "Estimated Ĵ vs true J (ground truth, never seen by the controller), "
        "Ĵ(0) = [−10, −1] px/deg"
    )
    fig.savefig(path)
    return path


def write_figures(
    outcomes: Sequence[RunOutcome], shares: dict[str, float | None], out_dir: Path
) -> list[Path]:
    """Write every figure of :data:`FIGURES` into ``out_dir``; return their paths."""
    series = [Series.of(o) for o in outcomes if o.result.rows.shape[0] > 0]
    return [
        joint_figure(series, 2, out_dir / "fig2_joint2.png"),
        joint_figure(series, 6, out_dir / "fig3_joint6.png"),
        j0_figure(series, shares, out_dir / "fig_j0_dependence.png"),
        jacobian_figure(series, out_dir / "fig_jacobian.png"),
    ]
