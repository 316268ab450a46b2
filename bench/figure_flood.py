"""GET /api/health latency during a flood of figure requests (a benchmark, not a test).

Starts a real ``pa10-servo serve`` subprocess (no live view, fresh data directory), makes
two short finished runs, then sends ``--figures`` concurrent GET /api/compare.png of both
runs at ``--size`` × ``--size`` px (default 48 at 2400 px, each its own connection) while
one client polls /api/health every 50 ms. Bounded: the flood is one burst of that many
requests; health polling stops when the last figure answered.

Figures (one JSON line): health latency p50/p95/p99/max [ms] during the flood, the
flood's wall time [s], the figures' status codes (200 rendered, 429 refused: over the
server's figure limit), and the same health latency with no flood, for reference.

Usage: ``python bench/figure_flood.py [--figures 48] [--size 2400]``.
"""

from __future__ import annotations

import argparse
import threading
import time
from collections import Counter
from typing import Any

import httpx
from live_timing import ServerProcess, emit, machine, percentiles_ms, temp_data_dir, wait_ended


def _runs(url: str) -> list[str]:
    body = {"preset": "case3", "overrides": {"pace": "fast", "feature_source": "projection"}}
    ids = []
    with httpx.Client(base_url=url, timeout=120.0) as c:
        for duration in (5.0, 6.0):
            overrides = body["overrides"] | {"duration_s": duration}
            r = c.post("/api/runs", json={"preset": "case3", "overrides": overrides})
            r.raise_for_status()
            ids.append(str(r.json()["id"]))
        for run_id in ids:
            wait_ended(c, run_id, 120.0)
    return ids


def _poll_health(url: str, stop: threading.Event, out: list[float]) -> None:
    with httpx.Client(base_url=url, timeout=120.0) as c:
        while not stop.is_set():
            t0 = time.perf_counter()
            c.get("/api/health").raise_for_status()
            out.append(time.perf_counter() - t0)
            stop.wait(0.05)


def bench(args: argparse.Namespace) -> dict[str, Any]:
    with temp_data_dir("figure-flood") as data, ServerProcess(data, view=False) as server:
        ids = _runs(server.url)
        quiet: list[float] = []
        stop = threading.Event()
        poller = threading.Thread(target=_poll_health, args=(server.url, stop, quiet))
        poller.start()
        time.sleep(2.0)
        stop.set()
        poller.join()

        codes: Counter[int] = Counter()
        lock = threading.Lock()
        path = f"/api/compare.png?ids={ids[0]},{ids[1]}&width_px={args.size}&height_px={args.size}"

        def one() -> None:
            with httpx.Client(base_url=server.url, timeout=600.0) as c:
                status = c.get(path).status_code
            with lock:
                codes[status] += 1

        during: list[float] = []
        stop = threading.Event()
        poller = threading.Thread(target=_poll_health, args=(server.url, stop, during))
        poller.start()
        t0 = time.perf_counter()
        flood = [threading.Thread(target=one) for _ in range(args.figures)]
        for t in flood:
            t.start()
        for t in flood:
            t.join()
        wall = time.perf_counter() - t0
        stop.set()
        poller.join()
        return {
            "bench": "figure_flood",
            "figures": args.figures,
            "size_px": args.size,
            "flood_wall_s": round(wall, 2),
            "status_codes": dict(sorted(codes.items())),
            "health_during_flood_ms": percentiles_ms(during),
            "health_polls_during_flood": len(during),
            "health_quiet_ms": percentiles_ms(quiet),
            "machine": machine(),
        }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--figures", type=int, default=48, help="concurrent figure requests")
    parser.add_argument("--size", type=int, default=2400, help="figure width = height [px]")
    emit(**bench(parser.parse_args()))


if __name__ == "__main__":
    main()
