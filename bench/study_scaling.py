"""Studies on 1 and 2 workers, and on the ray backend: prints JSON lines (not a test).

For each N (default 1, 2) the same study (``--runs`` CASE 3 runs of ``--cycles`` control
cycles, ``fast``, the feature source of ``--source``) runs on the local backend with
``--workers N`` (a run manager with ``max_parallel = N``: N worker processes), through
the same service the CLI and the server use. Figures: the study's wall time (its stored
start to end), aggregate cycles per second, the ratio to N = 1, the CPU the process and
its workers used, and how busy the workers were, from the stored runs: the runs' own loop
times (their summaries' ``wall_time_s``) over N × the study's wall time; each run's stored
span (started to ended) less its loop; the hand-over gap, from the stored end of a run to
the stored start of the run that took its slot (the k-th start after the (k - N)-th end);
the study's start to its first run's start and its last run's end to its own end. Then
(``--ray``) the same study on a local Ray instance with N CPUs (no dashboard): the
instance's start-up, and the study's wall time once it is up.

Usage: ``python bench/study_scaling.py [--runs 8] [--cycles 300] [--n 1 2] [--source
projection vision] [--ray]``.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from live_timing import emit, machine
from scaling import tree_cpu_seconds

import server  # noqa: F401  (selects the GL backend before MuJoCo loads)
from server.manager import RunManager
from server.store import RunStore, StudyStatus
from server.studies.service import StudyService
from server.studies.spec import StudySpec


def parse_time(stamp: str) -> float:
    """Seconds since the epoch of a store time stamp (``...T12:00:00.000000Z``)."""
    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def spec(runs: int, cycles: int, source: str) -> StudySpec:
    """``runs`` CASE 3 runs differing in gain (the same work each)."""
    gains = [round(0.04 + 0.005 * i, 4) for i in range(runs)]
    overrides = {"feature_source": source, "duration_s": cycles * 0.034}
    return StudySpec.model_validate(
        {
            "name": f"bench-{source}",
            "base": {"preset": "case3", "overrides": overrides},
            "grid": {"gain": gains},
        }
    )


def worker_use(runs: list[Any], workers: int, study: Any) -> dict[str, Any]:
    """How busy the workers were, from the runs' stored times and loop times [-; ms]."""
    t0, t1 = parse_time(study.started_at), parse_time(study.ended_at)
    wall_s = t1 - t0
    ran = [r for r in runs if r.started_at and r.ended_at]
    loops = [float((r.summary or {}).get("wall_time_s") or 0.0) for r in ran]
    starts = [parse_time(r.started_at) for r in ran]
    ends = [parse_time(r.ended_at) for r in ran]
    over = sorted((e - s - loop) * 1e3 for s, e, loop in zip(starts, ends, loops, strict=True))
    starts, ends = sorted(starts), sorted(ends)
    gaps = sorted((starts[k] - ends[k - workers]) * 1e3 for k in range(workers, len(starts)))

    def median(xs: list[float]) -> float | None:
        return xs[len(xs) // 2] if xs else None

    return {
        "workers_busy": sum(loops) / (workers * wall_s) if wall_s > 0 else None,
        "span_minus_loop_ms_median": median(over),
        "handover_gap_ms_median": median(gaps),
        "handover_gap_ms_max": gaps[-1] if gaps else None,
        "first_start_ms": (starts[0] - t0) * 1e3 if starts else None,
        "after_last_end_ms": (t1 - ends[-1]) * 1e3 if ends else None,
    }


def run_study(
    service: StudyService, s: StudySpec, backend: str, workers: int = 1
) -> dict[str, Any]:
    """Run one study to its end; its wall time, cycles and the CPU of this process tree."""
    cpu0 = tree_cpu_seconds(os.getpid())
    t0 = time.monotonic()
    study_id, n = service.create(s, backend)  # type: ignore[arg-type]
    while service.is_active(study_id):
        time.sleep(0.05)
    t1 = time.monotonic()
    cpu1 = tree_cpu_seconds(os.getpid())
    record = service.get(study_id)
    if record.status is not StudyStatus.FINISHED or record.reason:
        raise RuntimeError(f"study ended {record.status}: {record.reason}")
    runs = service.store.study_runs(study_id)
    cycles = sum(r.n_samples for r in runs)
    assert record.started_at and record.ended_at
    wall = parse_time(record.ended_at) - parse_time(record.started_at)
    return {
        "runs": n,
        "cycles": cycles,
        "wall_s": wall,
        "submit_to_end_s": t1 - t0,
        "aggregate_cycles_per_s": cycles / wall,
        "process_tree_cores": (cpu1 - cpu0) / (t1 - t0),
        "cycles_per_cpu_s": cycles / (cpu1 - cpu0) if cpu1 > cpu0 else None,
        **worker_use(runs, workers, record),
        "load_average_1min": os.getloadavg()[0],
    }


def main() -> None:
    """Parse the options, measure, print."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--runs", type=int, default=8, help="runs in the study")
    parser.add_argument("--cycles", type=int, default=300, help="control cycles per run")
    parser.add_argument("--n", type=int, nargs="+", default=[1, 2], help="workers")
    parser.add_argument(
        "--source", nargs="+", default=["projection"], choices=["vision", "projection"]
    )
    parser.add_argument("--ray", action="store_true", help="also on a local Ray instance")
    args = parser.parse_args()
    emit(**machine())
    for source in args.source:
        s = spec(args.runs, args.cycles, source)
        base: float | None = None
        for n in sorted(args.n):
            with tempfile.TemporaryDirectory(prefix="pa10-bench-study-") as tmp:
                store = RunStore(Path(tmp) / "runs.sqlite3")
                manager = RunManager(store, max_parallel=n, max_queue=2 * n, image_every=0)
                manager.start()
                service = StudyService(store, manager, ray_cpus=n)
                service.start()
                try:
                    r = run_study(service, s, "local", n)
                    base = base or (r["aggregate_cycles_per_s"] if n == 1 else None)
                    emit(
                        figure="study_local",
                        feature_source=source,
                        workers=n,
                        speedup_vs_one=r["aggregate_cycles_per_s"] / base if base else None,
                        **r,
                    )
                    if args.ray:
                        t0 = time.monotonic()
                        run_study(service, spec(1, 10, source), "ray")  # starts the instance
                        emit(figure="ray_start", ray_cpus=n, first_study_s=time.monotonic() - t0)
                        r = run_study(service, s, "ray", n)
                        emit(figure="study_ray", feature_source=source, ray_cpus=n, **r)
                finally:
                    service.shutdown()
                    manager.shutdown()
                    store.close()


if __name__ == "__main__":
    main()
