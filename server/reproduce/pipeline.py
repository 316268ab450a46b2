"""The whole reproduction: plan → run (with progress) → metrics → claims → figures → report."""

from __future__ import annotations

import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from server.reproduce.arm7 import (
    arm7_claims,
    arm7_metrics,
    arm7_plan,
    arm7_section,
    write_arm7_figures,
)
from server.reproduce.claims import Claim, evaluate
from server.reproduce.experiment import (
    FeatureSource,
    RunOutcome,
    RunSpec,
    plan,
    run_all,
)
from server.reproduce.figures import write_figures
from server.reproduce.methods import (
    methods_claims,
    methods_plan,
    methods_section,
    write_overlay,
)
from server.reproduce.methods import outcome_metrics as method_outcome_metrics
from server.reproduce.metrics import run_metrics
from server.reproduce.report import build_report, write_report
from server.sim.columns import SampleTable


@dataclass
class ReproduceResult:
    """What a reproduction produced.

    Attributes:
        claims: the evaluated claims.
        report: the data of ``report.json``.
        files: every file written, relative to the output folder.
    """

    claims: list[Claim]
    report: dict[str, Any]
    files: list[str]

    @property
    def all_passed(self) -> bool:
        """True when every claim holds."""
        return all(c.passed for c in self.claims)


def outcome_metrics(outcome: RunOutcome) -> dict[str, Any]:
    """The metrics of one run plus its identity, status and files."""
    spec, res = outcome.spec, outcome.result
    cfg = spec.config
    rng = cfg.joint_ranges_deg.get("w1")
    return {
        "label": spec.label,
        "case": spec.case,
        "J0": list(spec.J0),
        "alpha": list(cfg.alpha),
        "gain": cfg.gain,
        "phi2_cap": cfg.phi2_cap,
        "config_range_deg": list(rng) if rng else None,
        "status": res.status,
        "reason": res.reason,
        "csv": outcome.csv_name,
        "json": outcome.json_name,
        "wall_time_s": res.summary.wall_time_s,
        "settle_time_s": res.summary.settle_time_s,
        "rms_track_err_px": res.summary.rms_track_err_px,
        **run_metrics(cfg, res.summary, SampleTable(res.columns, res.rows)),
    }


def _tqdm_progress(
    quiet: bool,
) -> tuple[Callable[[RunSpec, int], Callable[[int, int], None]], list]:
    """A progress factory showing one tqdm bar per run (stderr), and the bars to close."""
    from tqdm import tqdm

    bars: list = []

    def factory(spec: RunSpec, index: int) -> Callable[[int, int], None]:
        bar = tqdm(
            total=spec.config.n_cycles,
            desc=f"{spec.key:<18}",
            unit="cycle",
            position=index,
            leave=True,
            disable=quiet,
            file=sys.stderr,
            dynamic_ncols=True,
        )
        bars.append(bar)

        def progress(k: int, n: int) -> None:
            bar.update(k - bar.n)
            if k >= n:
                bar.close()  # now, so that its elapsed time is the run's

        return progress

    return factory, bars


def reproduce(
    out_dir: Path,
    *,
    feature_source: FeatureSource = "vision",
    quick: bool = False,
    workers: int = 1,
    quiet: bool = False,
    methods: bool = True,
    arm7: bool = True,
) -> ReproduceResult:
    """Run the paper's experiment and write runs, figures and the report into ``out_dir``.

    Args:
        out_dir: output folder (created if missing).
        feature_source: "vision" (rendered image + tracker) or "projection".
        quick: the short schedule (a few seconds in projection mode).
        workers: runs executed at the same time, each in a worker process (default 1:
            one after another in this process, reusing its model and renderer).
        quiet: no progress bars.
        methods: also run the methods section (every control method on CASE 3's schedule,
            a sine target with and without feed-forward; docs/METHOD.md §Baselines).
        arm7: also run the seven-joint section (the presets arm7_point, arm7_pose,
            arm7_limits and a Φ3-only control; :mod:`server.reproduce.arm7`).
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    specs = plan(feature_source, quick)
    extra_specs = methods_plan(feature_source, quick) if methods else []
    arm7_specs = arm7_plan(feature_source) if arm7 else []
    factory, bars = _tqdm_progress(quiet)
    try:
        outcomes = run_all(
            specs + extra_specs + arm7_specs, out_dir, workers=workers, progress=factory
        )
    finally:
        for bar in bars:
            bar.close()
    paper = [o for o in outcomes if o.spec.section == "paper"]
    extra = [o for o in outcomes if o.spec.section in ("methods", "sine")]
    seven = [o for o in outcomes if o.spec.section == "arm7"]
    runs = {o.spec.key: outcome_metrics(o) for o in paper}
    claims = evaluate(runs)
    shares = {k: (m.get("share") or {}).get("s2") for k, m in runs.items()}
    figures = write_figures(paper, shares, out_dir)
    section = None
    if methods:
        mruns = {o.spec.key: method_outcome_metrics(o, quick=quick) for o in extra}
        claims += methods_claims(mruns)
        figures.append(write_overlay(extra, out_dir))
        section = methods_section(extra_specs, mruns, quick)
    section7 = None
    if arm7:
        aruns = {o.spec.key: arm7_metrics(o) for o in seven}
        claims += arm7_claims(aruns)
        arm7_figures = write_arm7_figures(seven, out_dir)
        figures += arm7_figures
        section7 = arm7_section(aruns, arm7_figures)
    report = build_report(
        specs,
        runs,
        claims,
        feature_source=feature_source,
        quick=quick,
        methods=section,
        arm7=section7,
    )
    md, js = write_report(report, out_dir)
    files = [o.csv_name for o in outcomes] + [o.json_name for o in outcomes]
    files += [p.name for p in figures] + [md.name, js.name]
    return ReproduceResult(claims, report, files)
