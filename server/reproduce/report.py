"""``report.json`` (the data) and ``report.md`` (the same, for people) of a reproduction."""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from server.export import to_jsonable
from server.reproduce.arm7 import arm7_markdown
from server.reproduce.claims import Claim
from server.reproduce.experiment import CASES, RunSpec
from server.reproduce.figures import FIGURES
from server.reproduce.methods import methods_markdown
from server.reproduce.metrics import MIDDLE_HALF_WIDTH, NEAR_LIMIT_DEG
from server.sim.config import StepsTarget
from server.versions import software_versions

FORMAT = "pa10-servo.reproduce.v1"
"""Value of the "format" key of ``report.json``."""

DIFFERENCES: list[dict[str, str]] = [
    {
        "topic": "Units",
        "paper": "not stated",
        "here": "features in pixels, joint angles in degrees at the controller's boundary: "
        "u [deg per sample], Ĵ [px/deg], Φ2 from angles in deg, Φ3 divided by its largest "
        "diagonal entry",
        "why": "the paper's numbers (Ĵ(0) = [−10, −1], K = 0.05, 2e−5 for Φ2) only make sense "
        "in some unit; px and deg make them work as printed (docs/METHOD.md §Units)",
    },
    {
        "topic": "Φ1 regulariser",
        "paper": "Φ = Φ1 = Ĵ⁺Ĵ",
        "here": "Φ = α1Φ1 + α2Φ2 + α3Φ3 + εI (ε = 1e−9), solved with a damped solve",
        "why": "Ĵ⁺Ĵ has rank m = 1 < n = 2, so Φ1⁻¹ does not exist and every solution has the "
        "same Φ1-cost; with εI CASE 1 becomes the least-norm solution Ĵ⁺, which shares the "
        "task in proportion to Ĵ's entries (docs/METHOD.md §Regulariser)",
    },
    {
        "topic": "Camera and tracker",
        "paper": "real hand camera, Fujitsu tracking vision (template correlation every 1/30 s)",
        "here": "a MuJoCo-rendered 320×240 hand image and a template tracker (32 px template, "
        "normalised correlation, sub-pixel) run every control period T = 34 ms; "
        "`--feature-source projection` uses the exact pinhole projection instead",
        "why": "no real robot; the tracker keeps the measurement step of the loop (the "
        "controller only ever sees the tracked pixel, never the camera model)",
    },
    {
        "topic": "Servo and torque",
        "paper": "PA10 velocity servos; torque command observed",
        "here": "each joint an `intvelocity` servo (the velocity command is integrated into a "
        "position target that a stiff PD loop tracks within the joint's torque limit); the "
        "torque is that servo's actuator force, gravity load included (docs/METHOD.md §Torque)",
        "why": "the real servo dynamics are not published; the heavily loaded shoulder spends "
        "far more torque than the wrist, which is what CASE 2 and 3 rely on",
    },
    {
        "topic": "Robot model",
        "paper": "the real PA10",
        "here": "a PA10-7C MJCF built from published link lengths, ranges and limits; "
        "joints 1, 3, 4, 5, 7 held, home posture S2 = 30°, W1 = 50° (camera horizontal)",
        "why": "no public PA10 model with real inertias exists (models/pa10/README.md)",
    },
    {
        "topic": "Target trajectory",
        "paper": "not given (one point moving vertically in the image)",
        "here": "a staircase designed here (see 'The target schedule')",
        "why": "the schedule must ask for more W1 motion than its range allows so that CASE 3 "
        "has to hand the task over to S2",
    },
    {
        "topic": "Φ2 at and beyond a limit",
        "paper": "φ = 1/((θ−θmin)(θmax−θ)) toward a limit, ε2 away",
        "here": "'toward' is judged from the last command, (θ − θmid)·u > 0; on or beyond a "
        "limit φ takes a finite cap (1e6 1/deg²)",
        "why": "a discrete step can cross a limit, where the formula would turn negative "
        "(docs/METHOD.md §Joint limits)",
    },
]
"""What differs from the paper, and why."""


def _schedule(spec: RunSpec) -> dict[str, Any]:
    sched = spec.config.target.schedule
    out: dict[str, Any] = {"target": spec.config.target.model_dump(mode="json")}
    if isinstance(sched, StepsTarget):
        levels = [s.offset_px[0] for s in sched.steps]
        times = [s.t_s for s in sched.steps]
        out |= {
            "amplitude_px": max(abs(v) for v in levels),
            "step_px": abs(levels[0]),
            "dwell_s": times[1] - times[0] if len(times) > 1 else None,
            "first_step_s": times[0],
            "last_step_s": times[-1],
        }
    out["duration_s"] = spec.config.duration_s
    return out


def _settings(specs: Sequence[RunSpec]) -> dict[str, Any]:
    c = specs[0].config
    return {
        "active_joints": c.active_joints,
        "features": c.features,
        "rho_deg2": c.rho,
        "W": "I",
        "gain": c.gain,
        "joint_ranges_deg": c.joint_ranges_deg,
        "control_period_s": c.control_period_s,
        "epsilon": c.epsilon,
        "eps2": c.eps2,
        "phi2_cap": c.phi2_cap,
        "alpha": {s.case: list(s.config.alpha) for s in specs},
        "J0": sorted({s.J0 for s in specs}, key=lambda j: -j[0]),
    }


def _rationale(schedule: Mapping[str, Any], runs: Mapping[str, Any]) -> str:
    jw = abs(runs["case1"]["jacobian"]["jtrue_initial"][1])
    amp = float(schedule.get("amplitude_px") or 0.0)
    lo, hi = runs["case1"]["config_range_deg"]
    step, dwell = float(schedule.get("step_px") or 0.0), schedule.get("dwell_s")
    gain = float(runs["case1"]["gain"])
    return (
        f"A target offset of A px needs A/|J_W1| of W1 alone. With |J_W1| = {jw:.1f} px/deg at "
        f"home, the staircase's ±{amp:g} px asks W1 for ±{amp / jw:.1f}°, i.e. "
        f"{2 * amp / jw:.0f}° of travel between its extremes, against the {hi - lo:g}° of its "
        f"range ({lo:g}–{hi:g}°, ±{(hi - lo) / 2:g}° about the home posture {(lo + hi) / 2:g}°). "
        "So in CASE 3 W1 must reach a limit and hand the rest of the task to S2: the hand-over "
        "the paper describes can only be seen if the task asks for more than the range "
        f"allows. The steps are small ({step:g} px every {dwell:g} s) so that each command "
        f"is small (the first command after a step asks for K·{step:g} px = "
        f"{gain * step:.1f} px of image motion, ≈ {gain * step / jw:.2f}° of W1): "
        "a discrete step then crosses a limit by only a little before Φ2 bites "
        "(docs/METHOD.md §Joint limits). "
        "With single ±60 px steps (the schedule used before) W1 crossed its limits by ≈ 0.8°."
    )


def _barrier_note(runs: Mapping[str, Any]) -> str:
    c3 = runs["case3"]
    lo, hi = c3["config_range_deg"]
    width = hi - lo
    a2 = c3["alpha"][1]
    phi = runs["case2"]["phi_diag_final"]
    ratio = phi["w1"] / phi["s2"]
    js2, jw1 = (abs(v) for v in c3["jacobian"]["jhat_final"])
    d_phi3 = a2 / (width * ratio)
    d_half = a2 / (width * jw1 / js2)
    r = c3["ranges"]["w1"]
    w = r["time_within"]
    cap = c3["phi2_cap"]
    return (
        f"Why W1 ends just beyond its limits: in the simulation the wrist spends far less "
        f"torque than the shoulder, so W1's normalised Φ3 is {ratio:.1e} (S2's is 1). "
        f"At a distance δ from a limit Φ2 adds ≈ α2/({width:g}°·δ); that exceeds W1's Φ3 "
        f"only within δ ≈ {d_phi3:.1e}° of the limit, and hands half of the task to S2 only "
        f"within δ ≈ {d_half:.0e}°. In effect Φ2 is a wall at the limit: a step carries W1 just "
        f"past it, φ2 takes its cap ({cap:g} 1/deg², α2·cap = {a2 * cap:g}), S2 takes over "
        f"and W1 stays parked up to {r['max_excursion_deg']:.2f}° beyond the limit while S2 "
        f"works, and leaves as soon as the task pulls it back. Hence W1 is strictly inside "
        f"its range {100 * w['0']:.0f} % of the time, within ±0.5° {100 * w['0.5']:.0f} % and "
        f"within ±1° {100 * w['1']:.0f} %. (CASE 2, without Φ2, swings W1 over "
        f"{runs['case2']['ranges']['w1']['min_reached_deg']:.1f}–"
        f"{runs['case2']['ranges']['w1']['max_reached_deg']:.1f}°.)"
    )


def build_report(
    specs: Sequence[RunSpec],
    runs: Mapping[str, Mapping[str, Any]],
    claims: Sequence[Claim],
    *,
    feature_source: str,
    quick: bool,
    methods: Mapping[str, Any] | None = None,
    arm7: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The report as JSON-able data.

    Args:
        specs: the runs, in order.
        runs: run key → metrics (with ``case``, ``J0``, ``status``, ``csv`` …).
        claims: the evaluated claims.
        feature_source: "vision" or "projection".
        quick: whether the short schedule was used.
        methods: the methods section (:func:`server.reproduce.methods.methods_section`),
            or None when it was not run.
        arm7: the seven-joint section (:func:`server.reproduce.arm7.arm7_section`), or None.
    """
    paper = next(s for s in specs if s.key == "case1")
    schedule = _schedule(paper)
    cmd = f"pa10-servo reproduce --out DIR --feature-source {feature_source}"
    return to_jsonable(
        {
            "format": FORMAT,
            "command": cmd + (" --quick" if quick else ""),
            "feature_source": feature_source,
            "quick": quick,
            "software": software_versions(),
            "all_passed": all(c.passed for c in claims),
            "settings": _settings(specs),
            "schedule": schedule,
            "schedule_rationale": _rationale(schedule, runs),
            "barrier_note": _barrier_note(runs),
            "claims": [
                {
                    "id": c.id,
                    "source": c.source,
                    "statement": c.statement,
                    "measured": c.measured,
                    "threshold": c.threshold,
                    "verdict": c.verdict,
                    "value": c.value,
                    "details": c.details,
                }
                for c in claims
            ],
            "runs": dict(runs),
            "figures": FIGURES,
            "differences": DIFFERENCES,
            "methods": dict(methods) if methods is not None else None,
            "arm7": dict(arm7) if arm7 is not None else None,
        }
    )


def _f(v: Any, fmt: str = ".3f") -> str:
    if isinstance(v, int | float) and math.isfinite(float(v)):
        return format(float(v), fmt)
    return "n/a"


def _vec(v: Any) -> str:
    return "[" + ", ".join(_f(x, ".2f") for x in v) + "]" if v else "n/a"


def _runs_table(runs: Mapping[str, Any]) -> list[str]:
    lines = [
        "| run | case | Ĵ(0) [px/deg] | S2 share | W1 share | W1 reached [deg] | final "
        "\\|e\\| [px] | final Ĵ [px/deg] | final J true [px/deg] | ∠(Ĵ, Ĵ(0)) [deg] | "
        "∠(Ĵ, J) [deg] | ‖(Ĵ−J)u‖/‖Ju‖ (final leg) | rms tracker error [px] | wall [s] |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for key, m in runs.items():
        jm = m.get("jacobian", {})
        r = m.get("ranges", {}).get("w1", {})
        share = m.get("share", {})
        lines.append(
            f"| `{key}` | {CASES[m['case']]} | {_vec(m['J0'])} | {_f(share.get('s2'))} | "
            f"{_f(share.get('w1'))} | {_f(r.get('min_reached_deg'), '.2f')}–"
            f"{_f(r.get('max_reached_deg'), '.2f')} | {_f(m.get('final_error_px'))} | "
            f"{_vec(jm.get('jhat_final'))} | {_vec(jm.get('jtrue_final'))} | "
            f"{_f(jm.get('angle_jhat_J0_deg'), '.4f')} | "
            f"{_f(jm.get('angle_jhat_jtrue_deg'), '.1f')} | "
            f"{_f(jm.get('prediction_error'))} | {_f(m.get('rms_track_err_px'))} | "
            f"{_f(m.get('wall_time_s'), '.1f')} |"
        )
    return lines


def _regimes_table(case3: Mapping[str, Any]) -> list[str]:
    lo, hi = case3["config_range_deg"]
    mid, half = 0.5 * (lo + hi), MIDDLE_HALF_WIDTH * (hi - lo)
    near = f"within {NEAR_LIMIT_DEG:g}° of a limit or beyond"
    names = {
        "middle": f"middle of the range ({mid - half:g}–{mid + half:g}°)",
        "near_limit_toward": f"{near}, task pushing W1 toward it",
        "near_limit_away": f"{near}, task pulling W1 away from it",
    }
    lines = [
        "| W1 regime | samples | Σ\\|Δθ\\| S2 [deg] | Σ\\|Δθ\\| W1 [deg] | S2 share | W1 share |",
        "|---|---|---|---|---|---|",
    ]
    for key, reg in case3["ranges"]["w1"]["regimes"].items():
        mo, sh = reg["motion_deg"], reg["share"]
        lines.append(
            f"| {names.get(key, key)} | {reg['n_samples']} | {_f(mo['s2'])} | {_f(mo['w1'])} | "
            f"{_f(sh['s2'])} | {_f(sh['w1'])} |"
        )
    return lines


def _cell(text: Any) -> str:
    """Text safe inside a Markdown table cell (``|`` escaped)."""
    return str(text).replace("|", "\\|")


def claims_table(claims: Sequence[Mapping[str, Any]]) -> list[str]:
    """The claims as Markdown table lines."""
    lines = [
        "| # | claim | source | measured | threshold | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for i, c in enumerate(claims, 1):
        mark = "**PASS**" if c["verdict"] == "PASS" else "**FAIL**"
        cells = (_cell(c["statement"]), _cell(c["source"]), _cell(c["measured"]))
        lines.append(f"| {i} | {' | '.join(cells)} | {_cell(c['threshold'])} | {mark} |")
    return lines


def render_markdown(report: Mapping[str, Any]) -> str:
    """``report.md`` from the data of :func:`build_report`."""
    s, sched, runs = report["settings"], report["schedule"], report["runs"]
    n_pass = sum(c["verdict"] == "PASS" for c in report["claims"])
    lo, hi = s["joint_ranges_deg"]["w1"]
    out = [
        "# Reproducing Ishida, Hosoda & Asada: measured claims",
        "",
        f"Produced by `{report['command']}` (feature source: **{report['feature_source']}**"
        + (", **quick** schedule" if report["quick"] else ", full schedule")
        + f"). **{n_pass} of {len(report['claims'])} claims hold.**",
        "",
        "Software: " + ", ".join(f"{k} {v}" for k, v in report["software"].items()) + ".",
        "",
        "Setup (the paper's): joints 2 (S2) and 6 (W1) move, the others are held; one image "
        f"feature, the marker's row v [px]; Ĵ(0) = [−10, −1] px/deg, ρ = {s['rho_deg2']:g} deg², "
        f"W = I, K = {s['gain']:g}, T = {1000 * s['control_period_s']:g} ms; only W1 has a "
        f"range, {lo:g}–{hi:g}°. CASE 1 Φ = Φ1, CASE 2 Φ = Φ3, CASE 3 Φ = 2e−5 Φ2 + 1.0 Φ3; "
        "CASE 1 and CASE 2 are repeated from Ĵ(0) = [−1, −10] and [−5, −5]. "
        '"Share" is a joint\'s share of Σ|Δθ|, the commanded joint motion summed over the run.',
        "",
        "## Claims",
        "",
        *claims_table(report["claims"]),
        "",
        "## The target schedule",
        "",
        f"Target offsets x_d − x(0) [px]: 0 → −{sched['amplitude_px']:g} → "
        f"+{sched['amplitude_px']:g} → 0 in steps of {sched['step_px']:g} px every "
        f"{sched['dwell_s']:g} s (from {sched['first_step_s']:g} s to {sched['last_step_s']:g} s)"
        f", then held until {sched['duration_s']:g} s.",
        "",
        report["schedule_rationale"],
        "",
        "## CASE 3: which joint moves where",
        "",
        *_regimes_table(runs["case3"]),
        "",
        report["barrier_note"],
        "",
        "## Every run",
        "",
        *_runs_table(runs),
        "",
        "CASE 1's Ĵ keeps the direction of Ĵ(0) (angle to Ĵ(0) ≈ 0) although it is far from "
        "the true J; its size adapts so that it explains the motion along that direction "
        "(docs/METHOD.md §Direction of Ĵ). In CASE 2 only the W1 entry is excited and it "
        "converges to the true one; "
        "the S2 entry stays at Ĵ(0). In CASE 3 both joints move and Ĵ approaches J.",
        "",
    ]
    if report.get("methods"):
        out += methods_markdown(report["methods"])
    if report.get("arm7"):
        out += arm7_markdown(report["arm7"])
    out += ["## Figures", ""]
    for name, caption in report["figures"].items():
        out += [f"![{caption}]({name})", "", f"*{caption}.*", ""]
    out += [
        "## What differs from the paper, and why",
        "",
        "| topic | paper | here | why |",
        "|---|---|---|---|",
    ]
    for d in report["differences"]:
        out.append(f"| {d['topic']} | {d['paper']} | {d['here']} | {d['why']} |")
    out += [
        "",
        "Data: every run's samples are in `<run>.csv` with a `<run>.json` sidecar (config, "
        "summary, units); this report's numbers are in `report.json`.",
        "",
    ]
    return "\n".join(out)


def write_report(report: Mapping[str, Any], out_dir: Path) -> tuple[Path, Path]:
    """Write ``report.json`` and ``report.md`` into ``out_dir``; return (md, json) paths."""
    js = out_dir / "report.json"
    md = out_dir / "report.md"
    js.write_text(json.dumps(report, ensure_ascii=False, indent=1, allow_nan=False) + "\n")
    md.write_text(render_markdown(report), encoding="utf-8")
    return md, js
