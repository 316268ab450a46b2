"""REST load during a realtime run: prints JSON lines (a benchmark, not a test).

Starts a real ``pa10-servo serve`` subprocess (its viser view on, no browser; free
loopback ports, a fresh data directory), starts a ``realtime`` CASE 3 ``vision`` run
and, once it runs, sends ``--requests`` GET /api/runs/{id} (default 2,000) from
``--clients`` concurrent clients (default 20; one asyncio task and connection each),
paced together at ``--rate`` requests/s (default 200). Bounded: the load ends after
that many requests; the run then goes on to its end.

Figures: requests/s achieved, latency p50/p95/p99/max, errors, the server process's CPU
per request (its worker processes not counted: a load-independent cost); the run's real-time
factor (whole run, and T / mean period), its control period p50/p95/p99/max, and the
real-time factor seen by the load (simulated time over wall time during the load,
from the ``n_samples`` the answers carry).

Usage: ``python bench/rest_load.py [--clients 20] [--rate 200] [--requests 2000]``.
"""

from __future__ import annotations

import argparse
import asyncio
import time
from typing import Any

import httpx
from live_timing import (
    ServerProcess,
    cpu_seconds,
    emit,
    machine,
    percentiles_ms,
    temp_data_dir,
    wait_ended,
)


async def load(
    url: str, run_id: str, clients: int, rate_hz: float, requests: int
) -> dict[str, Any]:
    """``requests`` GETs of the run from ``clients`` tasks, paced at ``rate_hz`` overall."""
    latency: list[float] = []
    errors: list[str] = []
    seen: list[tuple[float, int]] = []
    period = clients / rate_hz  # each task's own period
    sent = 0
    path = f"/api/runs/{run_id}"
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)

    async def task(i: int, client: httpx.AsyncClient, t0: float) -> None:
        nonlocal sent
        deadline = t0 + i * period / clients  # spread the tasks over one period
        while sent < requests:
            delay = deadline - time.perf_counter()
            if delay > 0:
                await asyncio.sleep(delay)
            deadline += period
            if sent >= requests:
                return
            sent += 1
            start = time.perf_counter()
            try:
                r = await client.get(path)
            except httpx.HTTPError as exc:
                errors.append(f"{type(exc).__name__}: {exc}")
                continue
            end = time.perf_counter()
            if r.status_code == 200:
                latency.append(end - start)
                seen.append((end, int(r.json()["n_samples"])))
            else:
                errors.append(f"HTTP {r.status_code}")

    async with httpx.AsyncClient(base_url=url, timeout=30.0, limits=limits) as client:
        t0 = time.perf_counter()
        await asyncio.gather(*(task(i, client, t0) for i in range(clients)))
        elapsed = time.perf_counter() - t0
    seen.sort()
    rtf = None
    if len(seen) > 10 and seen[-1][0] > seen[0][0]:
        rtf = (seen[-1][1] - seen[0][1]) * 0.034 / (seen[-1][0] - seen[0][0])
    return {
        "rest_clients": clients,
        "rest_target_rate_hz": rate_hz,
        "rest_requests": sent,
        "rest_elapsed_s": elapsed,
        "rest_achieved_rate_hz": sent / elapsed if elapsed else None,
        "rest_errors": len(errors),
        "rest_first_errors": errors[:5],
        "rest_latency": percentiles_ms(latency),
        "realtime_factor_during_load": rtf,
    }


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """One measurement: a server, a realtime vision run, the bounded load."""
    with (
        temp_data_dir("pa10-bench-rest-") as data,
        ServerProcess(data, view=True) as srv,
        httpx.Client(base_url=srv.url, timeout=10.0) as client,
    ):
        overrides = {"pace": "realtime", "feature_source": "vision"}
        overrides |= {"duration_s": args.duration}
        created = client.post("/api/runs", json={"preset": "case3", "overrides": overrides})
        created.raise_for_status()
        run_id = created.json()["id"]
        deadline = time.monotonic() + 60.0
        while client.get(f"/api/runs/{run_id}").json()["n_samples"] == 0:
            if time.monotonic() > deadline:
                raise RuntimeError("the run did not start")
            time.sleep(0.1)
        cpu0 = cpu_seconds(srv.pid)
        figures = asyncio.run(load(srv.url, run_id, args.clients, args.rate, args.requests))
        figures["server_cpu_ms_per_request"] = (
            1e3 * (cpu_seconds(srv.pid) - cpu0) / max(1, figures["rest_requests"])
        )
        client.post(f"/api/runs/{run_id}/stop")
        run = wait_ended(client, run_id, args.duration + 60.0)
    s = run["summary"] or {}
    mean_ms = s.get("control_period_ms_mean")
    return {
        "figure": "rest_load",
        "run_status": run["status"],
        "n_samples": run["n_samples"],
        **figures,
        "realtime_factor_whole_run": s.get("realtime_factor"),
        "realtime_factor_steady": (34.0 / mean_ms) if mean_ms else None,
        **{
            k: s.get(k)
            for k in (
                "control_period_ms_p50",
                "control_period_ms_p95",
                "control_period_ms_p99",
                "control_period_ms_max",
            )
        },
    }


def main() -> None:
    """Parse the options, measure, print."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--clients", type=int, default=20, help="concurrent clients")
    parser.add_argument("--rate", type=float, default=200.0, help="GET requests/s, all clients")
    parser.add_argument("--requests", type=int, default=2000, help="GET requests in all")
    parser.add_argument(
        "--duration", type=float, default=120.0, help="longest run [s] (stopped after the load)"
    )
    args = parser.parse_args()
    emit(**machine())
    emit(**bench(args))


if __name__ == "__main__":
    main()
