"""Which runs reproduce the paper (docs/METHOD.md §The experiment), and running them headless."""

from __future__ import annotations

import threading
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Literal

from server.export import run_meta, write_run_files
from server.sim.config import RunConfig, Target, preset, staircase
from server.sim.types import RunResult
from server.workers import RunHooks, WorkerPool, execute_run

FeatureSource = Literal["vision", "projection"]

PAPER_J0: tuple[float, float] = (-10.0, -1.0)
"""The paper's Ĵ(0) [px/deg] (S2, W1)."""

OTHER_J0: tuple[tuple[float, float], ...] = ((-1.0, -10.0), (-5.0, -5.0))
"""The other Ĵ(0) [px/deg] that CASE 1 and CASE 2 are repeated from."""

CASES: dict[str, str] = {
    "case1": "CASE 1: Φ = Φ1",
    "case2": "CASE 2: Φ = Φ3",
    "case3": "CASE 3: Φ = 2e-5 Φ2 + Φ3",
}
"""Preset name → label of the paper's three cases."""

QUICK_DURATION_S = 10.0
"""Length of a ``--quick`` run [s]."""


def quick_target() -> Target:
    """The ``--quick`` schedule: the full staircase compressed, 20 px every 0.6 s [px, s]."""
    return staircase(step_px=20.0, dwell_s=0.6, amplitude_px=60.0, start_s=0.5)


@dataclass(frozen=True)
class RunSpec:
    """One run of the reproduction.

    Attributes:
        key: file stem and report key, e.g. ``case1_J0_-1_-10``.
        case: preset name (``case1`` … ``case3``, ``arm7_*``).
        J0: Ĵ(0) (S2, W1) [px/deg]; empty when Ĵ(0) is measured by exploration.
        config: the validated run configuration.
        section: ``paper`` (the paper's cases), ``methods`` (CASE 3's schedule with each
            control method), ``sine`` (a moving target, with and without feed-forward) or
            ``arm7`` (the seven-joint presets, :mod:`server.reproduce.arm7`).
        title: the label's head instead of the case's (the methods sections).
    """

    key: str
    case: str
    J0: tuple[float, ...]
    config: RunConfig
    section: Literal["paper", "methods", "sine", "arm7"] = "paper"
    title: str | None = None

    @property
    def label(self) -> str:
        """Human label, e.g. ``CASE 1: Φ = Φ1, Ĵ(0) = [-1, -10]``."""
        head = CASES[self.case] if self.title is None else self.title
        if not self.J0:
            return f"{head}, Ĵ(0) measured by exploration"
        return f"{head}, Ĵ(0) = [" + ", ".join(f"{v:g}" for v in self.J0) + "] px/deg"


def _key(case: str, J0: tuple[float, float]) -> str:
    if J0 == PAPER_J0:
        return case
    return f"{case}_J0_{J0[0]:g}_{J0[1]:g}"


def plan(feature_source: FeatureSource = "vision", quick: bool = False) -> list[RunSpec]:
    """The runs: CASE 1, 2, 3 with the paper's settings; CASE 1 and 2 from each other Ĵ(0).

    Full runs use the presets unchanged (30 s, the paper schedule); ``quick`` runs use
    :func:`quick_target` for :data:`QUICK_DURATION_S`.
    """
    specs: list[RunSpec] = []
    wanted = [(c, PAPER_J0) for c in CASES] + [
        (c, j0) for c in ("case1", "case2") for j0 in OTHER_J0
    ]
    for case, J0 in wanted:
        overrides: dict[str, object] = {"feature_source": feature_source, "J0": [list(J0)]}
        if quick:
            overrides |= {"target": quick_target(), "duration_s": QUICK_DURATION_S}
        specs.append(RunSpec(_key(case, J0), case, J0, preset(case, overrides)))
    return specs


@dataclass
class RunOutcome:
    """A finished run and where its files are (names relative to the output folder)."""

    spec: RunSpec
    result: RunResult
    csv_name: str
    json_name: str


ProgressFactory = Callable[[RunSpec, int], Callable[[int, int], None]]
"""(spec, index) → a ``progress(k, n_cycles)`` callback for that run."""


def run_one(
    spec: RunSpec, out_dir: Path, progress: Callable[[int, int], None] | None
) -> RunOutcome:
    """Run ``spec`` headless (in this thread) and write ``<key>.csv`` + ``<key>.json``.

    Runs one after another in a thread reuse its compiled model and renderer.
    """
    return _written(spec, execute_run(spec.config, RunHooks(on_progress=progress)), out_dir)


def _written(spec: RunSpec, result: RunResult, out_dir: Path) -> RunOutcome:
    """Write a run's ``<key>.csv`` + ``<key>.json`` into ``out_dir``."""
    meta = run_meta(
        run=spec.key,
        preset=spec.case,
        section=spec.section,
        method=spec.config.method,
        label=spec.label,
        config=spec.config,
        status=result.status,
        reason=result.reason,
        summary=result.summary,
        events=result.events,
    )
    csv_path = out_dir / f"{spec.key}.csv"
    sidecar = write_run_files(csv_path, result.columns, result.rows, meta)
    return RunOutcome(spec, result, csv_path.name, sidecar.name)


def run_all(
    specs: Sequence[RunSpec],
    out_dir: Path,
    *,
    workers: int = 1,
    progress: ProgressFactory | None = None,
) -> list[RunOutcome]:
    """Run every spec, in spec order; ``workers`` > 1: that many worker processes at once.

    Each run owns its MuJoCo data, renderer and controller, so runs are independent and
    the results do not depend on ``workers`` (a worker runs the same code as this
    thread); with ``workers <= 1`` they run one after the other in the calling thread.
    """
    out_dir.mkdir(parents=True, exist_ok=True)
    lock = threading.Lock()

    def lazy(spec: RunSpec, i: int) -> Callable[[int, int], None] | None:
        """The run's progress callback, made when it first reports (its bar starts then)."""
        if progress is None:
            return None
        made: list[Callable[[int, int], None]] = []

        def report(k: int, n: int) -> None:
            with lock:
                if not made:
                    made.append(progress(spec, i))
            made[0](k, n)

        return report

    callbacks = [lazy(spec, i) for i, spec in enumerate(specs)]
    if workers <= 1:
        return [run_one(spec, out_dir, cb) for spec, cb in zip(specs, callbacks, strict=True)]
    with WorkerPool(min(workers, len(specs))) as pool:
        handles = [
            pool.submit(spec.key, spec.config, hooks=RunHooks(on_progress=cb))
            for spec, cb in zip(specs, callbacks, strict=True)
        ]
        return [_written(s, h.result(), out_dir) for s, h in zip(specs, handles, strict=True)]
