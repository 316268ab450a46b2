"""Parallel ``fast`` runs on the run manager: prints JSON lines (a benchmark, not a test).

For each N (default 1, 2) starts a real ``pa10-servo serve`` subprocess
(no view) with ``PA10_SERVO_MAX_PARALLEL=N``, submits N identical ``fast`` CASE 3
runs of ``--cycles`` control cycles each at once, and reads the runs' stored
start and end times. Figures per N and feature source: wall time (first start
to last end), aggregate cycles per second, mean cycles per second of one run,
and the speed-up of the aggregate over N = 1.

Each run executes in a worker process of the server's warm pool (``max_parallel + 1``
workers), so N runs use N processes.

Usage: ``python bench/scaling.py [--cycles 600] [--n 1 2] [--source vision projection]``.
"""

from __future__ import annotations

import argparse
import os
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from live_timing import ENDED, ServerProcess, cpu_seconds, emit, machine, temp_data_dir

from server.sim.types import RunStatus


def parse_time(stamp: str) -> float:
    """Seconds since the epoch of a store time stamp (``...T12:00:00.000000Z``)."""
    return datetime.fromisoformat(stamp.replace("Z", "+00:00")).timestamp()


def tree_cpu_seconds(pid: int) -> float:
    """CPU time [s] used so far by a process and all its descendants (its workers)."""
    total, todo = 0.0, [pid]
    while todo:
        p = todo.pop()
        try:
            total += cpu_seconds(p)
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return total


def measure(n: int, source: str, cycles: int) -> dict[str, Any]:
    """N parallel runs of one source on a fresh server with max_parallel = N."""
    env = {"PA10_SERVO_MAX_PARALLEL": str(n), "PA10_SERVO_MAX_QUEUE": str(max(16, n))}
    with (
        temp_data_dir("pa10-bench-scale-") as data,
        ServerProcess(data, view=False, env=env) as srv,
        httpx.Client(base_url=srv.url, timeout=30.0) as client,
    ):
        limits = client.get("/api/health").json()["limits"]
        if limits["max_parallel"] != n:
            raise RuntimeError(f"max_parallel is {limits['max_parallel']}, wanted {n}")
        overrides = {"pace": "fast", "feature_source": source, "duration_s": cycles * 0.034}
        body = {"preset": "case3", "overrides": overrides}
        ids = []
        cpu0, t0 = tree_cpu_seconds(srv.pid), time.monotonic()
        for _ in range(n):
            r = client.post("/api/runs", json=body)
            r.raise_for_status()
            ids.append(r.json()["id"])
        runs: list[dict[str, Any]] = []
        deadline = time.monotonic() + 600.0
        for run_id in ids:
            while time.monotonic() < deadline:
                run = client.get(f"/api/runs/{run_id}").json()
                if run["status"] in ENDED:
                    runs.append(run)
                    break
                time.sleep(0.1)
            else:
                raise RuntimeError(f"run {run_id} did not end")
        cpu1, t1 = tree_cpu_seconds(srv.pid), time.monotonic()
    bad = [r["status"] for r in runs if r["status"] != RunStatus.FINISHED]
    if bad:
        raise RuntimeError(f"runs did not finish: {bad}")
    start = min(parse_time(r["started_at"]) for r in runs)
    end = max(parse_time(r["ended_at"]) for r in runs)
    total = sum(int(r["n_samples"]) for r in runs)
    per_run = [int(r["n_samples"]) / float(r["summary"]["wall_time_s"]) for r in runs]
    return {
        "figure": "scaling",
        "feature_source": source,
        "n_parallel": n,
        "cycles_per_run": cycles,
        "wall_s": end - start,
        "aggregate_cycles_per_s": total / (end - start),
        "mean_run_cycles_per_s": sum(per_run) / len(per_run),
        "aggregate_realtime_factor": total * 0.034 / (end - start),
        # CPU of the server and its workers over the measurement (polling included): cores
        # actually obtained, and work per CPU second (flat in N when nothing serialises)
        "server_tree_cores": (cpu1 - cpu0) / (t1 - t0),
        "cycles_per_cpu_s": total / (cpu1 - cpu0) if cpu1 > cpu0 else None,
        "load_average_1min": os.getloadavg()[0],
    }


def main() -> None:
    """Parse the options, measure every N, print."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cycles", type=int, default=600, help="control cycles per run")
    parser.add_argument("--n", type=int, nargs="+", default=[1, 2], help="parallel runs")
    parser.add_argument(
        "--source", nargs="+", default=["vision", "projection"], choices=["vision", "projection"]
    )
    args = parser.parse_args()
    emit(**machine())
    for source in args.source:
        base: float | None = None
        for n in sorted(args.n):
            r = measure(n, source, args.cycles)
            if n == 1:
                base = r["aggregate_cycles_per_s"]
            r["speedup_vs_one"] = r["aggregate_cycles_per_s"] / base if base else None
            emit(**r)


if __name__ == "__main__":
    main()
