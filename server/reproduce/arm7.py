"""The seven-joint section: the presets ``arm7_point``, ``arm7_pose`` and ``arm7_limits``.

All seven PA10 joints servo marker points (2 features: the centre's u and v; 6: three
corners), Ĵ(0) is measured by a short exploratory motion, Φ = Φ2 (the PA10's ranges less
5°) + Φ3. The claims: every run converges to |e| ≤ 1 px on every feature; with Φ2 no joint
leaves its range; without Φ2 (``arm7_limits`` with Φ3 only) at least one does. Each claim
is judged on the numbers of the runs' summaries (``RunSummary``), like the paper's claims.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from server.figures import RunSeries, render
from server.reproduce.claims import Claim
from server.reproduce.experiment import FeatureSource, RunOutcome, RunSpec
from server.sim.config import JOINT_NAMES, PRESETS, preset

PRESET_NAMES: tuple[str, ...] = ("arm7_point", "arm7_pose", "arm7_limits")
"""The seven-joint presets the section runs, each as it is (Φ2 + Φ3)."""

CONTROL_KEY = "arm7_limits_phi3_only"
"""The control run: ``arm7_limits`` with Φ3 alone (α = (0, 0, 1))."""

CONTROL_ALPHA = (0.0, 0.0, 1.0)
"""(α1, α2, α3) of the control run: no Φ2."""

MAX_FINAL_ERROR_PX = 1.0
"""Every feature of every run must end within this of its target [px]."""

LEAVES_RANGE_DEG = 1.0
"""Without Φ2 a joint counts as having left its range this far beyond it [deg]."""

SECTION_SOURCE = "docs/METHOD.md §The experiment (seven joints)"
"""Where the section's claims come from."""

FIGURES: dict[str, str] = {
    "fig_arm7_pose_jacobian.png": "arm7_pose: Ĵ (solid) against the true J (dashed) "
    "[px/deg], one panel per entry of the 6 × 7 matrix (features c0, c1, c2 × joints)",
    "fig_arm7_limits_joints.png": "arm7_limits with Φ2 + Φ3 against Φ3 only: every joint's "
    "angle [deg] against time [s], its Φ2 range shaded",
    "fig_arm7_effort.png": "The three presets: each joint's share of the commanded motion "
    "[%] and its RMS torque [N·m]",
}
"""File name → caption of the section's figures (drawn by ``server.figures``)."""


def _title(name: str, control: bool = False) -> str:
    cfg = PRESETS[name][1]
    m, n = len(cfg.features), len(cfg.active_joints)
    phi = "Φ3 only" if control else "Φ2 + Φ3"
    return f"{name} ({m} features × {n} joints, {phi})"


def arm7_plan(feature_source: FeatureSource = "vision") -> list[RunSpec]:
    """The runs of the section: each preset as it is, then the Φ3-only control.

    The presets are short (8–12 s) and run at full length in ``--quick`` too.
    """
    base: dict[str, object] = {"feature_source": feature_source}
    specs = [
        RunSpec(name, name, (), preset(name, base), section="arm7", title=_title(name))
        for name in PRESET_NAMES
    ]
    control = preset("arm7_limits", base | {"alpha": list(CONTROL_ALPHA)})
    title = _title("arm7_limits", control=True)
    specs.append(RunSpec(CONTROL_KEY, "arm7_limits", (), control, section="arm7", title=title))
    return specs


def _num(x: Any) -> float | None:
    if isinstance(x, int | float) and math.isfinite(float(x)):
        return float(x)
    return None


def arm7_metrics(outcome: RunOutcome) -> dict[str, Any]:
    """The numbers of one run of the section, all from its summary.

    Keys: ``key``, ``preset``, ``label``, ``control`` (the Φ3-only run), ``alpha``,
    ``features`` (m), ``joints`` (n), ``status``, ``reason``, ``csv``, ``json``,
    ``final_abs_error_px`` {feature: [px]}, ``final_error_px`` (largest [px]),
    ``motion_share`` {joint: [-]}, ``measured_motion_share`` {joint: [-]},
    ``max_excursion_deg`` {joint: [deg]} (beyond its Φ2 range, 0 inside),
    ``samples_outside`` {joint: [-]}, ``worst_joint`` / ``worst_excursion_deg`` (the
    joint that went furthest beyond its range [deg]), ``rms_tau_Nm`` {joint: [N·m]},
    ``rms_track_err_px`` (tracked vs projected point [px]), ``cycles_per_wall_s``
    [1/s], ``realtime_factor`` [-], ``explore_cycles`` [-], ``J0_measured`` [px/deg],
    ``sim_time_s`` [s], ``wall_time_s`` [s].
    """
    spec, res = outcome.spec, outcome.result
    s = res.summary
    excursion = {j: u.max_excursion_deg for j, u in s.joint_ranges.items()}
    worst = max(excursion, key=lambda j: excursion[j]) if excursion else None
    return {
        "key": spec.key,
        "preset": spec.case,
        "label": spec.label,
        "section": spec.section,
        "control": spec.key == CONTROL_KEY,
        "alpha": list(spec.config.alpha),
        "features": list(s.features),
        "joints": list(s.joints),
        "status": str(res.status),
        "reason": res.reason,
        "csv": outcome.csv_name,
        "json": outcome.json_name,
        "n_samples": s.n_samples,
        "final_abs_error_px": dict(s.final_abs_error_px),
        "final_error_px": s.final_error_px,
        "motion_share": dict(s.motion_share),
        "measured_motion_share": dict(s.measured_motion_share),
        "max_excursion_deg": excursion,
        "samples_outside": {j: u.samples_outside for j, u in s.joint_ranges.items()},
        "worst_joint": worst,
        "worst_excursion_deg": excursion[worst] if worst is not None else None,
        "rms_tau_Nm": dict(s.rms_tau_Nm),
        "rms_track_err_px": s.rms_track_err_px,
        "cycles_per_wall_s": s.cycles_per_wall_s,
        "realtime_factor": s.realtime_factor,
        "explore_cycles": s.explore_cycles,
        "J0_measured": s.J0_measured,
        "sim_time_s": s.sim_time_s,
        "wall_time_s": s.wall_time_s,
    }


Arm7Runs = Mapping[str, Mapping[str, Any]]
"""Run key → :func:`arm7_metrics`."""


def arm7_claims(runs: Arm7Runs) -> list[Claim]:
    """The section's claims (thresholds in the module constants).

    ``A1``: every run (the presets and the control) finishes with |e| ≤
    :data:`MAX_FINAL_ERROR_PX` on every feature; ``A2``: with Φ2 no joint leaves its
    range (no sample outside, excursion 0) in any preset; ``A3``: in ``arm7_limits``
    with Φ3 only at least one joint goes :data:`LEAVES_RANGE_DEG` or more beyond its
    range (so it is Φ2 that keeps the joints in range).
    """
    claims: list[Claim] = []
    failed = [k for k, m in runs.items() if m.get("status") != "finished"]
    worst_e: float | None = None
    ok = bool(runs) and not failed
    parts = []
    for m in runs.values():
        errs = [_num(v) for v in (m.get("final_abs_error_px") or {}).values()]
        if not errs or any(e is None for e in errs) or len(errs) != len(m.get("features", [])):
            ok = False
            parts.append(f"{m['key']}: n/a")
            continue
        top = max(e for e in errs if e is not None)
        worst_e = top if worst_e is None else max(worst_e, top)
        parts.append(f"{m['key']}: ≤ {top:.3f} px on its {len(errs)} features")
    claims.append(
        Claim(
            id="A1",
            source=SECTION_SOURCE,
            statement="Seven joints, Ĵ(0) measured by exploration: every run finishes and "
            "brings every feature (2 or 6) to its final target",
            measured="; ".join(parts) + (f" (not finished: {', '.join(failed)})" if failed else ""),
            threshold=f"all finished, final |e| ≤ {MAX_FINAL_ERROR_PX:g} px on every feature",
            passed=ok and worst_e is not None and worst_e <= MAX_FINAL_ERROR_PX,
            value=worst_e,
            details={k: dict(m.get("final_abs_error_px") or {}) for k, m in runs.items()},
        )
    )
    with_phi2 = {k: m for k, m in runs.items() if not m.get("control")}
    parts, worst_x, ok = [], None, bool(with_phi2)
    for m in with_phi2.values():
        x = _num(m.get("worst_excursion_deg"))
        outside = sum((m.get("samples_outside") or {}).values())
        if x is None or len(m.get("max_excursion_deg") or {}) != len(m.get("joints", [])):
            ok = False
            parts.append(f"{m['key']}: n/a")
            continue
        worst_x = x if worst_x is None else max(worst_x, x)
        ok = ok and outside == 0
        who = f" ({str(m['worst_joint']).upper()})" if x > 0 else " (no joint left its range)"
        parts.append(f"{m['key']}: largest excursion {x:.3f}°{who}, {outside} samples outside")
    claims.append(
        Claim(
            id="A2",
            source=SECTION_SOURCE,
            statement="With Φ2 (α2 = 1, the PA10's ranges less 5°) no joint of any "
            "seven-joint preset leaves its range",
            measured="; ".join(parts) or "n/a",
            threshold="every joint: excursion 0°, no sample outside its range",
            passed=ok and worst_x is not None and worst_x <= 0.0,
            value=worst_x,
        )
    )
    control = next((m for m in runs.values() if m.get("control")), None)
    x = _num(control.get("worst_excursion_deg")) if control else None
    left = (
        {j: v for j, v in (control.get("max_excursion_deg") or {}).items() if v > 0}
        if control
        else {}
    )
    claims.append(
        Claim(
            id="A3",
            source=SECTION_SOURCE + " (control)",
            statement="It is Φ2 that keeps the joints in range: arm7_limits with Φ3 only "
            "(α = (0, 0, 1)) takes at least one joint out of its range",
            measured=(
                f"largest excursion {x:.2f}° ({str(control['worst_joint']).upper()}); joints "
                "outside their range: "
                + (", ".join(f"{j.upper()} {v:.2f}°" for j, v in left.items()) or "none")
                if x is not None and control is not None
                else "n/a"
            ),
            threshold=f"some joint ≥ {LEAVES_RANGE_DEG:g}° beyond its range",
            passed=x is not None and x >= LEAVES_RANGE_DEG,
            value=x,
        )
    )
    return claims


def _f(v: Any, fmt: str = ".3f") -> str:
    x = _num(v)
    return "n/a" if x is None else format(x, fmt)


def _pct(v: Any) -> str:
    x = _num(v)
    return "—" if x is None else f"{100 * x:.1f}"


def arm7_tables(runs: Arm7Runs) -> list[str]:
    """The markdown tables of the section: one row per run each."""
    lines = [
        "| run | m × n | Φ | final \\|e\\| per feature [px] | largest excursion beyond a "
        "range [deg] | tracker RMS vs projection [px] | cycles per second [1/s] | "
        "real-time factor [-] | status |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for key, m in runs.items():
        errs = ", ".join(f"{f} {_f(v)}" for f, v in (m.get("final_abs_error_px") or {}).items())
        worst = m.get("worst_joint")
        exc = f"{_f(m.get('worst_excursion_deg'), '.2f')}" + (
            f" ({str(worst).upper()})" if worst and (m.get("worst_excursion_deg") or 0) > 0 else ""
        )
        phi = "Φ3" if m.get("control") else "Φ2 + Φ3"
        lines.append(
            f"| `{key}` | {len(m.get('features', []))} × {len(m.get('joints', []))} | {phi} | "
            f"{errs or 'n/a'} | {exc} | {_f(m.get('rms_track_err_px'))} | "
            f"{_f(m.get('cycles_per_wall_s'), '.1f')} | {_f(m.get('realtime_factor'), '.2f')} | "
            f"{m.get('status')} |"
        )
    names = list(JOINT_NAMES)
    head = " | ".join(n.upper() for n in names)
    lines += [
        "",
        "Share of the commanded motion Σ|u| per joint [%] and, below, each joint's "
        "largest excursion beyond its Φ2 range [deg] (0: it stayed inside):",
        "",
        f"| run | {head} |",
        "|---|" + "---|" * len(names),
    ]
    for key, m in runs.items():
        share = m.get("motion_share") or {}
        lines.append(f"| `{key}` share | " + " | ".join(_pct(share.get(n)) for n in names) + " |")
    for key, m in runs.items():
        beyond = m.get("max_excursion_deg") or {}
        lines.append(
            f"| `{key}` excursion | " + " | ".join(_f(beyond.get(n), ".2f") for n in names) + " |"
        )
    return lines


def write_arm7_figures(outcomes: Sequence[RunOutcome], out_dir: Path) -> list[Path]:
    """The section's figures (:data:`FIGURES`) into ``out_dir``, drawn by ``server.figures``."""
    series = {
        o.spec.key: RunSeries(
            columns=list(o.result.columns),
            rows=np.asarray(o.result.rows, dtype=np.float64),
            config=o.spec.config,
            label=o.spec.title or o.spec.key,
            summary=o.result.summary.model_dump(mode="json"),
        )
        for o in outcomes
        if o.spec.section == "arm7" and o.result.rows.shape[0] > 0
    }
    wanted = [
        ("fig_arm7_pose_jacobian.png", "jacobian", ["arm7_pose"]),
        ("fig_arm7_limits_joints.png", "joints", ["arm7_limits", CONTROL_KEY]),
        ("fig_arm7_effort.png", "effort", list(PRESET_NAMES)),
    ]
    paths = []
    for name, kind, keys in wanted:
        runs = [series[k] for k in keys if k in series]
        if not runs:
            continue
        path = out_dir / name
        path.write_bytes(render(kind, runs, title=FIGURES[name]))
        paths.append(path)
    return paths


def arm7_section(runs: Arm7Runs, figures: Sequence[Path]) -> dict[str, Any]:
    """The report's data of the section (JSON-able)."""
    return {
        "presets": {n: PRESETS[n][0] for n in PRESET_NAMES},
        "control": {"key": CONTROL_KEY, "alpha": list(CONTROL_ALPHA)},
        "thresholds": {
            "max_final_error_px": MAX_FINAL_ERROR_PX,
            "leaves_range_deg": LEAVES_RANGE_DEG,
        },
        "figures": {p.name: FIGURES[p.name] for p in figures},
        "runs": dict(runs),
    }


def arm7_markdown(section: Mapping[str, Any]) -> list[str]:
    """The seven-joint section of ``report.md``."""
    lines = [
        "## Seven joints: marker points, Ĵ(0) by exploration",
        "",
        "All seven joints servo marker points tracked by the ArUco tracker (in vision mode): "
        "`arm7_point` the centre's u and v (2 × 7, five spare joints), `arm7_pose` three "
        "corners (6 × 7, one spare joint), `arm7_limits` `arm7_point` started with W2 6° "
        "short of its Φ2 limit. Ĵ(0) is measured by a 0.5° exploratory move of each joint; "
        "Φ = Φ2 + Φ3 on the PA10's ranges less 5° (α = (0, 1, 1)); the control "
        f"`{CONTROL_KEY}` is `arm7_limits` with Φ3 only. Claims A1–A3 in the table above.",
        "",
    ]
    for name, text in section["presets"].items():
        lines.append(f"- `{name}`: {text}")
    lines += ["", *arm7_tables(section["runs"]), ""]
    for name, caption in section["figures"].items():
        lines += [f"![{caption}]({name})", "", f"*{caption}.*", ""]
    return lines
