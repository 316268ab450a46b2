"""Parallel ``fast`` runs on the run manager: prints JSON lines (a benchmark, not a test).

For each N (default 1, 2) starts a real ``pa10-servo serve`` subprocess
(no view) with ``PA10_SERVO_MAX_PARALLEL=N``, warms it up with N runs of 50 cycles,
submits N identical ``fast`` CASE 3 runs of ``--cycles`` control cycles each at once,
and reads the runs' stored start and end times. Figures per N and feature source: wall
time (first start to last end), aggregate cycles per second, mean cycles per second of
one run, and the speed-up of the aggregate over N = 1.

Each run executes in a worker process of the server's warm pool (``max_parallel + 1``
workers), so N runs use N processes. The CPU they used is split into the server process's
(REST, the reader threads that store the rows, the run starts and ends) and the workers'.

Then (unless ``--no-bare``) the machine's own ceiling for the same work: N processes that
each execute the same run in-process (``server.workers.execute_run``: no server, no
pipes, no store), warmed up by a short run, started together at a barrier. Its speed-up
from 1 to N is what the hardware gives N such runs; the server's speed-up can only
approach it.

Usage: ``python bench/scaling.py [--cycles 600] [--n 1 2] [--source vision projection]
[--no-bare]``.
"""

from __future__ import annotations

import argparse
import multiprocessing as mp
import os
import time
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
from live_timing import ENDED, ServerProcess, cpu_seconds, emit, machine, temp_data_dir

from server.sim.types import RunStatus

POLL_S = 0.25
"""How often the bench asks whether a run has ended [s]: the times come from the store, so
this only sets how much of the machine the polling itself takes (~5 ms of CPU, client and
server, a request)."""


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


def process_tree(pid: int) -> list[int]:
    """A process and all its descendants (the server and its workers), right now."""
    found, todo = [], [pid]
    while todo:
        p = todo.pop()
        found.append(p)
        try:
            for task in Path(f"/proc/{p}/task").iterdir():
                todo += [int(c) for c in (task / "children").read_text().split()]
        except (FileNotFoundError, ProcessLookupError):
            continue
    return found


def cpu_of(pids: list[int]) -> dict[int, float]:
    """CPU time [s] used so far by each of these processes (the ones still there)."""
    out = {}
    for p in pids:
        try:
            out[p] = cpu_seconds(p)
        except (FileNotFoundError, ProcessLookupError):
            continue
    return out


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
        # N short runs first, as the bare runs warm up: each worker's first run pays for
        # first calls (imports, caches), which is not what the speed-up is about
        warm = {"preset": "case3", "overrides": overrides | {"duration_s": 50 * 0.034}}
        for warm_id in [client.post("/api/runs", json=warm).json()["id"] for _ in range(n)]:
            while client.get(f"/api/runs/{warm_id}").json()["status"] not in ENDED:
                time.sleep(POLL_S)
        ids = []
        pids = process_tree(srv.pid)  # the workers are warm by now: no new ones start
        per0 = cpu_of(pids)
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
                time.sleep(POLL_S)
            else:
                raise RuntimeError(f"run {run_id} did not end")
        cpu1, t1 = tree_cpu_seconds(srv.pid), time.monotonic()
        per1 = cpu_of(pids)
    server_cpu = per1.get(srv.pid, 0.0) - per0.get(srv.pid, 0.0)
    workers_cpu = sum(per1[p] - per0[p] for p in per1 if p != srv.pid and p in per0)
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
        # the server process alone (REST polling included) and the workers alone
        "server_cores": server_cpu / (t1 - t0),
        "workers_cores": workers_cpu / (t1 - t0),
        "server_cpu_us_per_cycle": 1e6 * server_cpu / total,
        "workers_cpu_us_per_cycle": 1e6 * workers_cpu / total,
        "load_average_1min": os.getloadavg()[0],
    }


def _bare_child(config_json: str, barrier: Any, results: Any) -> None:
    """One bare run (in a process of its own): warm up, wait for the others, run."""
    import server  # noqa: F401  (selects the GL backend before MuJoCo loads)
    from server.sim.config import RunConfig
    from server.workers import execute_run

    config = RunConfig.model_validate_json(config_json)
    execute_run(config.model_copy(update={"duration_s": 50 * config.control_period_s}))
    barrier.wait()
    cpu0, t0 = time.process_time(), time.time()
    result = execute_run(config)
    results.put((t0, time.time(), time.process_time() - cpu0, len(result.rows)))


def measure_bare(n: int, source: str, cycles: int) -> dict[str, Any]:
    """N processes that each execute the same run in-process at once (no server)."""
    from server.sim.config import preset

    overrides = {"pace": "fast", "feature_source": source, "duration_s": cycles * 0.034}
    config_json = preset("case3", overrides).model_dump_json()
    ctx = mp.get_context("forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn")
    barrier, results = ctx.Barrier(n), ctx.Queue()
    args = (config_json, barrier, results)
    procs = [ctx.Process(target=_bare_child, args=args) for _ in range(n)]
    for p in procs:
        p.start()
    got = [results.get(timeout=600.0) for _ in procs]
    for p in procs:
        p.join()
    wall = max(g[1] for g in got) - min(g[0] for g in got)
    total = sum(g[3] for g in got)
    return {
        "figure": "bare",
        "feature_source": source,
        "n_parallel": n,
        "cycles_per_run": cycles,
        "wall_s": wall,
        "aggregate_cycles_per_s": total / wall,
        "cpu_us_per_cycle": 1e6 * sum(g[2] for g in got) / total,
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
    parser.add_argument(
        "--no-bare", action="store_true", help="skip the bare runs (the machine's ceiling)"
    )
    args = parser.parse_args()
    emit(**machine())
    kinds = [measure] if args.no_bare else [measure, measure_bare]
    for source in args.source:
        for kind in kinds:
            base: float | None = None
            for n in sorted(args.n):
                r = kind(n, source, args.cycles)
                if n == 1:
                    base = r["aggregate_cycles_per_s"]
                r["speedup_vs_one"] = r["aggregate_cycles_per_s"] / base if base else None
                emit(**r)


if __name__ == "__main__":
    main()
