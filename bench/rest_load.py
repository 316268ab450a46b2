"""REST load during a realtime run: prints JSON lines (a benchmark, not a test).

Starts a real ``pa10-servo serve`` subprocess (its viser view on, no browser; free
loopback ports, a fresh data directory), starts a ``realtime`` CASE 3 ``vision`` run
and, once it runs:

1. measures the server process's CPU while nothing but the run and the view go on
   (``server_idle_cores``, subtracted from every per-request figure below);
2. sends ``--sequential`` GET /api/health and GET /api/runs/{id} one after the other from
   one connection: the server's CPU per request of each (health is the middleware stack,
   uvicorn and FastAPI alone);
3. sends ``--requests`` GET /api/runs/{id} (default 2,000) from ``--clients`` concurrent
   clients (default 20; one asyncio task and keep-alive connection each), paced together
   at ``--rate`` requests/s (default 200). Bounded: the load ends after that many
   requests; the run is then stopped.

Figures: requests/s achieved, latency p50/p95/p99/max, errors, the server process's CPU
per request (gross, and net of its idle CPU; its worker processes not counted: a
load-independent cost), this client's own CPU per request; the run's real-time factor
(whole run, and T / mean period), its control period p50/p95/p99/max, and the real-time
factor during the load: simulated time (``live.t_s`` of the answers, the worker's latest
snapshot, at most 10 ms old) over wall time, and the same from ``n_samples`` (stored in
batches every 0.5 s: over a 10 s load that one is only good to about ±5 %).

``--client raw`` (the default) sends the requests over plain asyncio streams (HTTP/1.1,
keep-alive; ~0.1 ms of client CPU a request), ``--client httpx`` through httpx's
AsyncClient (~4 ms a request: on 2 cores the client then takes as much CPU as the
server, and its own event loop's delays count as latency).

Usage: ``python bench/rest_load.py [--clients 20] [--rate 200] [--requests 2000]
[--sequential 300] [--client raw|httpx]``.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import time
from typing import Any, Protocol
from urllib.parse import urlsplit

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


def own_cpu_seconds() -> float:
    """User + system CPU time of this process so far [s]."""
    t = os.times()
    return t.user + t.system


class Getter(Protocol):
    """One client connection: ``await get(path) -> (status, body)``."""

    async def get(self, path: str) -> tuple[int, bytes]: ...

    async def aclose(self) -> None: ...


class RawConnection:
    """One keep-alive HTTP/1.1 connection over asyncio streams (GET only; the server's
    answers carry Content-Length). Reconnects when the server closed it."""

    def __init__(self, url: str) -> None:
        parts = urlsplit(url)
        self.host, self.port = parts.hostname or "127.0.0.1", parts.port or 80
        self._head = f"Host: {parts.netloc}\r\nUser-Agent: rest_load\r\n\r\n".encode()
        self._reader: asyncio.StreamReader | None = None
        self._writer: asyncio.StreamWriter | None = None

    async def get(self, path: str) -> tuple[int, bytes]:
        for attempt in (0, 1):
            if self._writer is None:
                self._reader, self._writer = await asyncio.open_connection(self.host, self.port)
            assert self._reader is not None and self._writer is not None
            try:
                self._writer.write(f"GET {path} HTTP/1.1\r\n".encode() + self._head)
                head = await self._reader.readuntil(b"\r\n\r\n")
            except (ConnectionError, asyncio.IncompleteReadError):
                await self.aclose()
                if attempt:
                    raise
                continue
            lines = head.decode("latin-1").split("\r\n")
            status = int(lines[0].split(" ", 2)[1])
            length, close = 0, False
            for line in lines[1:]:
                name, _, value = line.partition(":")
                name = name.strip().lower()
                if name == "content-length":
                    length = int(value)
                elif name == "connection" and value.strip().lower() == "close":
                    close = True
            body = await self._reader.readexactly(length)
            if close:
                await self.aclose()
            return status, body
        raise ConnectionError("unreachable")

    async def aclose(self) -> None:
        if self._writer is not None:
            self._writer.close()
            with contextlib.suppress(ConnectionError):
                await self._writer.wait_closed()
        self._reader = self._writer = None


class HttpxConnection:
    """The same through a shared httpx AsyncClient."""

    def __init__(self, client: httpx.AsyncClient) -> None:
        self._client = client

    async def get(self, path: str) -> tuple[int, bytes]:
        r = await self._client.get(path)
        return r.status_code, r.content

    async def aclose(self) -> None:
        return None


async def load(
    url: str, run_id: str, clients: int, rate_hz: float, requests: int, kind: str = "raw"
) -> dict[str, Any]:
    """``requests`` GETs of the run from ``clients`` tasks, paced at ``rate_hz`` overall."""
    latency: list[float] = []
    errors: list[str] = []
    seen: list[tuple[float, int, float | None]] = []  # (wall, n_samples, live t_s)
    period = clients / rate_hz  # each task's own period
    sent = 0
    path = f"/api/runs/{run_id}"
    limits = httpx.Limits(max_connections=clients, max_keepalive_connections=clients)

    async def task(i: int, conn: Getter, t0: float) -> None:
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
                status, body = await conn.get(path)
            except (httpx.HTTPError, OSError, asyncio.IncompleteReadError) as exc:
                errors.append(f"{type(exc).__name__}: {exc}")
                continue
            end = time.perf_counter()
            if status == 200:
                latency.append(end - start)
                run = json.loads(body)
                live = run["live"] or {}
                seen.append((end, int(run["n_samples"]), live.get("t_s")))
            else:
                errors.append(f"HTTP {status}")

    async with httpx.AsyncClient(base_url=url, timeout=30.0, limits=limits) as client:
        conns: list[Getter] = [
            RawConnection(url) if kind == "raw" else HttpxConnection(client) for _ in range(clients)
        ]
        cpu0, t0 = own_cpu_seconds(), time.perf_counter()
        await asyncio.gather(*(task(i, conns[i], t0) for i in range(clients)))
        elapsed = time.perf_counter() - t0
        client_cpu = own_cpu_seconds() - cpu0
        for conn in conns:
            await conn.aclose()
    seen.sort()
    rtf = rtf_samples = None
    timed = [(w, t) for w, _, t in seen if t is not None]
    if len(timed) > 10 and timed[-1][0] > timed[0][0]:
        rtf = (timed[-1][1] - timed[0][1]) / (timed[-1][0] - timed[0][0])
    if len(seen) > 10 and seen[-1][0] > seen[0][0]:
        rtf_samples = (seen[-1][1] - seen[0][1]) * 0.034 / (seen[-1][0] - seen[0][0])
    return {
        "rest_client": kind,
        "rest_clients": clients,
        "rest_target_rate_hz": rate_hz,
        "rest_requests": sent,
        "rest_elapsed_s": elapsed,
        "rest_achieved_rate_hz": sent / elapsed if elapsed else None,
        "rest_errors": len(errors),
        "rest_first_errors": errors[:5],
        "rest_latency": percentiles_ms(latency),
        "client_cpu_ms_per_request": 1e3 * client_cpu / max(1, sent),
        "realtime_factor_during_load": rtf,
        "realtime_factor_during_load_from_n_samples": rtf_samples,
    }


async def sequential(
    url: str, paths: dict[str, str], n: int, pid: int, idle: float
) -> dict[str, Any]:
    """``n`` GETs of each path one after the other on one connection: latency and the
    server's CPU per request net of its idle CPU ``idle`` [cores]."""
    out: dict[str, Any] = {}
    conn = RawConnection(url)
    try:
        for name, path in paths.items():
            await conn.get(path)  # connected, warm
            latency = []
            cpu0, t0 = cpu_seconds(pid), time.perf_counter()
            for _ in range(n):
                start = time.perf_counter()
                status, _ = await conn.get(path)
                latency.append(time.perf_counter() - start)
                if status != 200:
                    raise RuntimeError(f"GET {path}: HTTP {status}")
            wall, cpu = time.perf_counter() - t0, cpu_seconds(pid) - cpu0
            out[f"sequential_{name}_server_cpu_ms_per_request"] = 1e3 * (cpu - idle * wall) / n
            out[f"sequential_{name}_latency"] = percentiles_ms(latency)
    finally:
        await conn.aclose()
    return out


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """One measurement: a server, a realtime vision run, sequential requests, the load."""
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
        cpu0, t0 = cpu_seconds(srv.pid), time.perf_counter()
        time.sleep(args.idle)
        idle = (cpu_seconds(srv.pid) - cpu0) / (time.perf_counter() - t0)
        paths = {"health": "/api/health", "run": f"/api/runs/{run_id}"}
        figures: dict[str, Any] = {"server_idle_cores": idle}
        if args.sequential > 0:
            figures |= asyncio.run(sequential(srv.url, paths, args.sequential, srv.pid, idle))
        cpu0 = cpu_seconds(srv.pid)
        figures |= asyncio.run(
            load(srv.url, run_id, args.clients, args.rate, args.requests, args.client)
        )
        cpu = cpu_seconds(srv.pid) - cpu0
        n = max(1, figures["rest_requests"])
        figures["server_cpu_ms_per_request"] = 1e3 * cpu / n
        figures["server_cpu_ms_per_request_net"] = (
            1e3 * (cpu - idle * figures["rest_elapsed_s"]) / n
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
    parser.add_argument(
        "--sequential", type=int, default=300, help="sequential GETs of each kind (0: none)"
    )
    parser.add_argument("--idle", type=float, default=3.0, help="idle CPU window [s]")
    parser.add_argument(
        "--client", choices=("raw", "httpx"), default="raw", help="the load's HTTP client"
    )
    args = parser.parse_args()
    emit(**machine())
    emit(**bench(args))


if __name__ == "__main__":
    main()
