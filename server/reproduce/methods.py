"""The methods section: CASE 3's schedule and goal run with every control method.

The paper's method against plain pseudo-inverse, Liégeois's gradient projection,
Chan–Dubey's weighted least norm (all over the same estimate Ĵ) and a calibrated IBVS
that is handed the true Jacobian (an oracle); and a sine target with and without
feed-forward. The methods: docs/METHOD.md §Baselines.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib.figure import Figure

from core import method_class, method_names
from server.reproduce.claims import Claim
from server.reproduce.experiment import (
    PAPER_J0,
    QUICK_DURATION_S,
    FeatureSource,
    RunOutcome,
    RunSpec,
    quick_target,
)
from server.sim.columns import SampleTable
from server.sim.config import JOINT_NAMES, RunConfig, SineTarget, Target, preset

METHOD_J0S: tuple[tuple[float, float], ...] = ((-10.0, -1.0), (-1.0, -10.0))
"""Ĵ(0) [px/deg] every method starts from: the paper's, and the one that favours W1."""

RANGE_JOINT = "w1"
"""The joint whose range (47–53°) the methods must keep."""

MAX_EXCURSION_DEG = 0.5
"""A method keeps W1 in range when it never goes further than this beyond it [deg]
(the bound of the paper's CASE 3 claim)."""

LEAVES_RANGE_DEG = 3.0
"""A method does not keep W1 in range when it goes this far beyond it [deg]."""

FEEDFORWARD_RATIO = 0.5
"""Feed-forward must cut the sine run's RMS error at least to this fraction [-]."""

SINE_AMPLITUDE_PX = 30.0
"""Amplitude of the sine target [px]."""

SINE_METHOD = "adaptive_wpinv"
"""The method of the sine runs (the paper's, with CASE 3's Φ)."""

FIGURE = "fig_methods_w1.png"
"""File of the overlay figure."""

FIGURE_CAPTION = (
    "Joint 6 (W1) angle [deg] against time [s] with every method, CASE 3's schedule, "
    "W1 range 47–53° shaded; left Ĵ(0) = [−10, −1], right [−1, −10] px/deg"
)


def sine_target(quick: bool) -> tuple[Target, float]:
    """The moving target of the feed-forward runs and its period [s].

    ``A sin(2π t / P)`` about x(0), A = :data:`SINE_AMPLITUDE_PX`, P = 8 s (5 s quick).
    """
    period = 5.0 if quick else 8.0
    sched = SineTarget(amplitude_px=[SINE_AMPLITUDE_PX], period_s=period)
    return Target(schedule=sched), period


SINE_DURATION_S = 30.0
"""Length of a full sine run [s] (``--quick``: :data:`QUICK_DURATION_S`)."""


def _key(section: str, name: str, J0: tuple[float, float]) -> str:
    tail = "" if J0 == PAPER_J0 else f"_J0_{J0[0]:g}_{J0[1]:g}"
    return f"{section}_{name}{tail}"


def methods_plan(feature_source: FeatureSource = "vision", quick: bool = False) -> list[RunSpec]:
    """The runs of the methods section.

    Every method from every Ĵ(0) of :data:`METHOD_J0S` with CASE 3's settings, schedule
    and goal (W1 in 47–53°, little torque; the paper's method with CASE 3's Φ), then the
    paper's method on :func:`sine_target` without and with feed-forward. ``quick`` uses
    :func:`~server.reproduce.experiment.quick_target` and shorter runs.
    """
    base: dict[str, object] = {"feature_source": feature_source}
    if quick:
        base |= {"target": quick_target(), "duration_s": QUICK_DURATION_S}
    specs: list[RunSpec] = []
    for J0 in METHOD_J0S:
        for name in method_names():
            cfg = preset("case3", base | {"J0": [list(J0)], "method": name})
            title = f"{method_class(name).title}, CASE 3's schedule"
            key = _key("methods", name, J0)
            specs.append(RunSpec(key, "case3", J0, cfg, section="methods", title=title))
    target, _ = sine_target(quick)
    duration = QUICK_DURATION_S if quick else SINE_DURATION_S
    for ff in (False, True):
        over = {"J0": [list(PAPER_J0)], "method": SINE_METHOD, "target": target}
        cfg = preset("case3", base | over | {"duration_s": duration, "feedforward": ff})
        title = (
            f"{method_class(SINE_METHOD).title}, sine target, feed-forward {'on' if ff else 'off'}"
        )
        key = "sine_feedforward" if ff else "sine"
        specs.append(RunSpec(key, "case3", PAPER_J0, cfg, section="sine", title=title))
    return specs


def outcome_metrics(outcome: RunOutcome, *, quick: bool) -> dict[str, Any]:
    """The metrics of one methods-section run plus its identity, status and files.

    The RMS error of a sine run is taken from its second period on (the first lets Ĵ
    learn); of a methods run over the whole run.
    """
    spec, res = outcome.spec, outcome.result
    cfg = spec.config
    _, period = sine_target(quick)
    since = period if spec.section == "sine" else 0.0
    return {
        "key": spec.key,
        "label": spec.label,
        "section": spec.section,
        "method": cfg.method,
        "oracle": method_class(cfg.method).oracle,
        "feedforward": cfg.feedforward,
        "J0": list(spec.J0),
        "status": str(res.status),
        "reason": res.reason,
        "csv": outcome.csv_name,
        "json": outcome.json_name,
        "settle_time_s": res.summary.settle_time_s,
        "wall_time_s": res.summary.wall_time_s,
        "rms_since_s": since,
        **method_metrics(cfg, res.columns, res.rows, rms_since_s=since),
    }


def method_metrics(
    config: RunConfig,
    columns: Sequence[str],
    rows: np.ndarray,
    *,
    rms_since_s: float = 0.0,
) -> dict[str, Any]:
    """The numbers of one methods run.

    Keys: ``w1_min_deg`` / ``w1_max_deg`` (W1 reached [deg]), ``w1_max_excursion_deg``
    (furthest beyond the range, 0 inside [deg]), ``w1_time_outside_s`` (time strictly
    outside the range [s]), ``torque_sq_integral`` (∫τ²dt = Σ τ(k)² T per active joint
    [N²·m²·s]), ``motion_deg`` and ``share`` (Σ|u| per active joint [deg] and its share
    [-]), ``final_error_px`` (|e| of the last sample [px]), ``rms_error_px`` and
    ``max_error_px`` (RMS and largest |e| from ``rms_since_s`` on [px]).
    """
    s = SampleTable(columns, rows)
    out: dict[str, Any] = {"n_samples": s.n}
    if s.n == 0:
        return out
    T = config.control_period_s
    names = config.active_joint_names
    rng = config.joint_ranges_deg.get(RANGE_JOINT)
    if rng is not None:
        lo, hi = rng
        theta = s[f"theta_{JOINT_NAMES.index(RANGE_JOINT) + 1}_deg"]
        beyond = np.maximum(lo - theta, theta - hi)
        out |= {
            "w1_range_deg": [lo, hi],
            "w1_min_deg": float(theta.min()),
            "w1_max_deg": float(theta.max()),
            "w1_max_excursion_deg": float(max(0.0, beyond.max())),
            "w1_time_outside_s": float(np.count_nonzero(beyond > 0.0) * T),
        }
    out["torque_sq_integral"] = {
        n: float(np.sum(s[f"tau_{j}_Nm"] ** 2) * T)
        for j, n in zip(config.active_joints, names, strict=True)
    }
    motion = {
        n: float(np.nansum(np.abs(s[f"u_{j}_deg"])))
        for j, n in zip(config.active_joints, names, strict=True)
    }
    total = sum(motion.values())
    out["motion_deg"] = motion
    out["share"] = {n: (v / total if total > 0 else None) for n, v in motion.items()}
    e = s.block([f"e_{i}_px" for i in range(1, len(config.features) + 1)])
    out["final_error_px"] = float(np.abs(e[-1]).max())
    win = s["t_s"] >= rms_since_s - 1e-9
    out["rms_error_px"] = float(np.sqrt(np.mean(e[win] ** 2))) if np.any(win) else None
    out["max_error_px"] = float(np.abs(e[win]).max()) if np.any(win) else None
    return out


def _num(x: Any) -> float | None:
    if isinstance(x, int | float) and math.isfinite(float(x)):
        return float(x)
    return None


def _j0_text(J0: Sequence[float]) -> str:
    return f"[{J0[0]:g}, {J0[1]:g}]"


MethodRuns = Mapping[str, Mapping[str, Any]]
"""Run key → metrics with ``method``, ``J0``, ``status`` (and ``feedforward`` for sines)."""


def _of(runs: MethodRuns, method: str) -> list[Mapping[str, Any]]:
    return [m for m in runs.values() if m.get("method") == method and m.get("section") == "methods"]


def _excursions(runs: MethodRuns, method: str) -> tuple[float | None, str]:
    vals, parts = [], []
    for m in _of(runs, method):
        x = _num(m.get("w1_max_excursion_deg"))
        vals.append(x)
        parts.append(f"Ĵ(0) = {_j0_text(m['J0'])}: {x:.2f}°" if x is not None else "n/a")
    worst = None if not vals or any(v is None for v in vals) else max(vals)  # type: ignore[type-var]
    return worst, "; ".join(parts)


def methods_claims(runs: MethodRuns) -> list[Claim]:
    """The measured claims of the methods section (thresholds in the module constants)."""
    src = "docs/METHOD.md §Baselines"
    claims: list[Claim] = []
    for method, cid in (("adaptive_gradient_projection", "M1"), ("adaptive_wln", "M2")):
        worst, text = _excursions(runs, method)
        claims.append(
            Claim(
                id=cid,
                source=src,
                statement=f"{method_class(method).title} keeps W1 in its range 47–53° "
                "from every Ĵ(0), up to the small crossing of a discrete step",
                measured=f"largest excursion beyond the range {text}",
                threshold=f"≤ {MAX_EXCURSION_DEG:g}° for every Ĵ(0)",
                passed=worst is not None and worst <= MAX_EXCURSION_DEG,
                value=worst,
            )
        )
    pinv = {tuple(m["J0"]): m for m in _of(runs, "adaptive_pinv")}
    flipped = pinv.get(METHOD_J0S[1])
    paper = pinv.get(METHOD_J0S[0])
    x_flip = _num(flipped.get("w1_max_excursion_deg")) if flipped else None
    x_paper = _num(paper.get("w1_max_excursion_deg")) if paper else None
    claims.append(
        Claim(
            id="M3",
            source=src,
            statement="The plain pseudo-inverse does not guard the range: from a Ĵ(0) that "
            "favours W1 it takes W1 out of 47–53° (from the paper's Ĵ(0) it stays inside "
            "only because that Ĵ(0) hands the task to S2)",
            measured=f"largest excursion Ĵ(0) = {_j0_text(METHOD_J0S[1])}: "
            f"{x_flip if x_flip is None else f'{x_flip:.2f}°'}; "
            f"Ĵ(0) = {_j0_text(METHOD_J0S[0])}: "
            f"{x_paper if x_paper is None else f'{x_paper:.2f}°'}",
            threshold=f"≥ {LEAVES_RANGE_DEG:g}° from Ĵ(0) = {_j0_text(METHOD_J0S[1])}",
            passed=x_flip is not None and x_flip >= LEAVES_RANGE_DEG,
            value=x_flip,
        )
    )
    sines = {bool(m.get("feedforward")): m for m in runs.values() if m.get("section") == "sine"}
    plain = _num(sines[False].get("rms_error_px")) if False in sines else None
    ff = _num(sines[True].get("rms_error_px")) if True in sines else None
    ratio = ff / plain if plain and ff is not None else None
    claims.append(
        Claim(
            id="M4",
            source=src + " (feed-forward)",
            statement="Feed-forward J#·(x_d(k+1) − x_d(k)) cuts the RMS tracking error of a "
            "sine target at least in half (the paper's method, CASE 3's Φ)",
            measured=f"RMS error without {plain if plain is None else f'{plain:.2f} px'}, "
            f"with {ff if ff is None else f'{ff:.2f} px'} (ratio "
            f"{ratio if ratio is None else f'{ratio:.3f}'})",
            threshold=f"ratio ≤ {FEEDFORWARD_RATIO:g}",
            passed=ratio is not None and ratio <= FEEDFORWARD_RATIO,
            value=ratio,
        )
    )
    claims.append(_torque_claim(runs, src))
    done = [m for m in runs.values() if m.get("section") in ("methods", "sine")]
    failed = [m["key"] for m in done if m.get("status") != "finished"]
    errs = [_num(m.get("final_error_px")) for m in done if m.get("section") == "methods"]
    worst_e = None if not errs or any(e is None for e in errs) else max(errs)  # type: ignore[type-var]
    claims.append(
        Claim(
            id="M6",
            source=src,
            statement="Every method finishes and brings the feature to its final target",
            measured=f"{len(done) - len(failed)} of {len(done)} finished"
            + (f" (failed: {', '.join(failed)})" if failed else "")
            + f"; largest final |e| {worst_e if worst_e is None else f'{worst_e:.3f} px'}",
            threshold="all finished, final |e| ≤ 1 px",
            passed=not failed and worst_e is not None and worst_e <= 1.0,
            value=worst_e,
        )
    )
    return claims


def _torque_claim(runs: MethodRuns, src: str) -> Claim:
    """M5: the paper's method spends the least S2 torque, from every Ĵ(0)."""
    parts, ok, margins = [], True, []
    for J0 in METHOD_J0S:
        at = {
            m["method"]: _num((m.get("torque_sq_integral") or {}).get("s2"))
            for m in runs.values()
            if m.get("section") == "methods" and tuple(m["J0"]) == J0
        }
        own = at.get("adaptive_wpinv")
        others = [v for k, v in at.items() if k != "adaptive_wpinv"]
        if own is None or not others or any(v is None for v in others):
            ok = False
            continue
        least = min(v for v in others if v is not None)
        margins.append(1.0 - own / least)
        ok = ok and own <= least
        parts.append(
            f"Ĵ(0) = {_j0_text(J0)}: paper {own:.0f}, least other {least:.0f} N²·m²·s"
            f" ({100 * (1.0 - own / least):.1f} % less)"
        )
    return Claim(
        id="M5",
        source=src,
        statement="The paper's method spends the least torque on the heavily loaded S2 "
        "(∫τ²dt; mostly its gravity load, so the differences are small)",
        measured="; ".join(parts) or "n/a",
        threshold="S2 ∫τ²dt of adaptive_wpinv ≤ that of every other method, for every Ĵ(0)",
        passed=ok and len(margins) == len(METHOD_J0S),
        value=min(margins) if margins else None,
    )


def _f(v: Any, fmt: str = ".3f") -> str:
    x = _num(v)
    return "n/a" if x is None else format(x, fmt)


def methods_table(runs: MethodRuns) -> list[str]:
    """The markdown table of the methods runs, one row per method and Ĵ(0)."""
    lines = [
        "| method | Ĵ(0) [px/deg] | W1 reached [deg] | largest excursion [deg] | time outside "
        "[s] | ∫τ²dt S2 [N²·m²·s] | ∫τ²dt W1 [N²·m²·s] | S2 share | W1 share | final \\|e\\| "
        "[px] | settle [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    order = {n: i for i, n in enumerate(method_names())}
    rows = sorted(
        (m for m in runs.values() if m.get("section") == "methods"),
        key=lambda m: (tuple(m["J0"]) != METHOD_J0S[0], order.get(m["method"], 99)),
    )
    for m in rows:
        tq, sh = m.get("torque_sq_integral", {}), m.get("share", {})
        name = f"`{m['method']}`" + (" (oracle)" if method_class(m["method"]).oracle else "")
        lines.append(
            f"| {name} | {_j0_text(m['J0'])} | {_f(m.get('w1_min_deg'), '.2f')}–"
            f"{_f(m.get('w1_max_deg'), '.2f')} | {_f(m.get('w1_max_excursion_deg'), '.2f')} | "
            f"{_f(m.get('w1_time_outside_s'), '.2f')} | {_f(tq.get('s2'), '.0f')} | "
            f"{_f(tq.get('w1'), '.3f')} | {_f(sh.get('s2'))} | {_f(sh.get('w1'))} | "
            f"{_f(m.get('final_error_px'))} | {_f(m.get('settle_time_s'), '.2f')} |"
        )
    return lines


def sine_table(runs: MethodRuns) -> list[str]:
    """The markdown table of the sine runs (with and without feed-forward)."""
    lines = [
        "| run | feed-forward | RMS error [px] | largest \\|e\\| [px] | W1 reached [deg] |",
        "|---|---|---|---|---|",
    ]
    for key, m in runs.items():
        if m.get("section") != "sine":
            continue
        lines.append(
            f"| `{key}` | {'on' if m.get('feedforward') else 'off'} | "
            f"{_f(m.get('rms_error_px'), '.2f')} | {_f(m.get('max_error_px'), '.2f')} | "
            f"{_f(m.get('w1_min_deg'), '.2f')}–{_f(m.get('w1_max_deg'), '.2f')} |"
        )
    return lines


METHOD_COLORS = {
    "adaptive_wpinv": "tab:green",
    "adaptive_pinv": "tab:blue",
    "adaptive_gradient_projection": "tab:orange",
    "adaptive_wln": "tab:red",
    "calibrated_ibvs": "black",
}


def overlay_figure(
    series: Sequence[tuple[str, tuple[float, ...], np.ndarray, np.ndarray]],
    range_deg: tuple[float, float],
    path: Path,
) -> Path:
    """W1(t) of every method, one panel per Ĵ(0).

    Args:
        series: (method, Ĵ(0), t [s], W1 angle [deg]) per run.
        range_deg: W1's range (lo, hi) [deg], shaded.
        path: the PNG to write.
    """
    fig = Figure(figsize=(11.0, 4.2), dpi=130, layout="constrained")
    axes = fig.subplots(1, len(METHOD_J0S), sharey=True, squeeze=False)[0]
    for ax, J0 in zip(axes, METHOD_J0S, strict=True):
        ax.axhspan(*range_deg, color="0.5", alpha=0.15, lw=0, label="W1 range")
        for method, j0, t, w1 in series:
            if tuple(j0) != J0:
                continue
            oracle = method_class(method).oracle
            ax.plot(
                t,
                w1,
                color=METHOD_COLORS.get(method, "gray"),
                lw=1.3,
                ls="--" if oracle else "-",
                label=method + (" (oracle)" if oracle else ""),
            )
        ax.set_title(f"Ĵ(0) = {_j0_text(J0)} px/deg")
        ax.set_xlabel("time t [s]")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("W1 (joint 6) angle [deg]")
    axes[-1].legend(loc="best", fontsize=8)
    fig.savefig(path)
    return path


def write_overlay(outcomes: Sequence[RunOutcome], out_dir: Path) -> Path:
    """The overlay figure of the methods runs, :data:`FIGURE` in ``out_dir``."""
    series = []
    rng: tuple[float, float] = (47.0, 53.0)
    for o in outcomes:
        if o.spec.section != "methods":
            continue
        s = SampleTable(o.result.columns, o.result.rows)
        w1 = s[f"theta_{JOINT_NAMES.index(RANGE_JOINT) + 1}_deg"]
        series.append((o.spec.config.method, o.spec.J0, s["t_s"], w1))
        r = o.spec.config.joint_ranges_deg.get(RANGE_JOINT)
        if r is not None:
            rng = (float(r[0]), float(r[1]))
    return overlay_figure(series, rng, out_dir / FIGURE)


def methods_section(specs: Sequence[RunSpec], runs: MethodRuns, quick: bool) -> dict[str, Any]:
    """The report's data of the methods section (JSON-able)."""
    _, period = sine_target(quick)
    first = next((s.config for s in specs if s.section == "methods"), None)
    return {
        "methods": [
            {
                "name": n,
                "title": method_class(n).title,
                "reference": method_class(n).reference,
                "oracle": method_class(n).oracle,
            }
            for n in method_names()
        ],
        "J0s": [list(j) for j in METHOD_J0S],
        "k_H_deg2": first.k_H_deg2 if first else None,
        "wln_cap": first.wln_cap if first else None,
        "sine": {
            "method": SINE_METHOD,
            "amplitude_px": SINE_AMPLITUDE_PX,
            "period_s": period,
            "rms_since_s": period,
        },
        "figure": {"name": FIGURE, "caption": FIGURE_CAPTION},
        "runs": dict(runs),
    }


def methods_markdown(section: Mapping[str, Any]) -> list[str]:
    """The methods section of ``report.md``."""
    runs = section["runs"]
    sine = section["sine"]
    fig = section["figure"]
    lines = [
        "## Methods side by side",
        "",
        "CASE 3's schedule and goal (keep W1 in 47–53°, spend little torque) run with every "
        "control method of docs/METHOD.md §Baselines, from the paper's Ĵ(0) = [−10, −1] and "
        "from [−1, −10], which favours W1. All adaptive methods share the estimator (eq. 3), "
        "the gain and Ĵ(0); `calibrated_ibvs` is an **oracle**: it is handed the true "
        "Jacobian each cycle, which no uncalibrated controller has. Gradient projection uses "
        f"k_H = {section['k_H_deg2']:g} deg² per period, WLN caps its weights at "
        f'{section["wln_cap"]:g}. "Time outside" counts the samples with W1 strictly '
        'outside its range; ∫τ²dt = Σ τ(k)² T over the run; "settle" is the time after '
        "the last target change from which |e| stays below 1 px.",
        "",
        *methods_table(runs),
        "",
        f"![{fig['caption']}]({fig['name']})",
        "",
        f"*{fig['caption']}.*",
        "",
        _torque_note(runs),
        "",
        f"**Moving target.** x_d = x(0) + {sine['amplitude_px']:g} px · sin(2π t / "
        f"{sine['period_s']:g} s), the paper's method with CASE 3's Φ, without and with "
        "feed-forward (docs/METHOD.md §Baselines); the RMS error is taken from "
        f"t = {sine['rms_since_s']:g} s on.",
        "",
        *sine_table(runs),
        "",
    ]
    return lines


def _torque_note(runs: MethodRuns) -> str:
    """What the ∫τ² column says, with the measured spread between methods."""
    s2 = [
        _num((m.get("torque_sq_integral") or {}).get("s2"))
        for m in runs.values()
        if m.get("section") == "methods"
    ]
    vals = [v for v in s2 if v is not None]
    if not vals:
        return ""
    spread = 100.0 * (max(vals) - min(vals)) / min(vals)
    return (
        "S2 carries almost all of the torque whatever the method, because it holds the arm "
        f"against gravity: its ∫τ²dt differs between the methods by at most {spread:.1f} %, "
        "and the wrist's is tiny. The paper's method saves S2 torque by moving the light W1 "
        "wherever W1 may go (up to its limits, where Φ2 stops it); gradient projection and "
        "WLN keep W1 near the middle of its range and let S2 do more of the work."
    )
