"""Live timing under load: prints JSON lines (a benchmark, not a test).

Starts a real ``pa10-servo serve`` subprocess (REST API and viser view on free
loopback ports, a fresh data directory), opens the viser page in a headless
Chromium (Debian's, through playwright), starts a ``realtime`` CASE 3 run in
``vision`` mode and, for the run's duration, drives REST requests at a fixed
rate (default 50/s: GET the run, GET /api/health, GET a page of samples, and a
PATCH of the gain once a second) from a client thread.

Figures: the run's wall-clock control period p50/p95/p99/max and the work per
cycle (from the run summary, measured by the run itself), the real-time factor
(whole run, and steady state = T / mean period), REST latency p50/p95/p99 per
request kind and overall, the request rate achieved, and the server's CPU use.

With ``--pin`` the browser (and the bench's own client) run on CPU 0 and the server
with its worker processes on CPU 1 (``taskset``), so that the browser's rendering
cannot take the control loop's core.

Usage: ``python bench/live_timing.py [--duration 60] [--rate 50] [--no-browser] [--pin]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from chromium import CHROMIUM, CHROMIUM_FLAGS

import server  # noqa: F401  (picks MUJOCO_GL as the server does, for the machine line)
from server.sim.types import TERMINAL_STATUSES, RunStatus

ROOT = Path(__file__).resolve().parent.parent
ENDED = TERMINAL_STATUSES  # the server's RunStatus values (str enum: compares with JSON text)


def emit(**fields: object) -> None:
    """Print one JSON line."""
    print(json.dumps(fields), flush=True)


def free_port() -> int:
    """A TCP port on the loopback interface that is free right now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def rss_bytes(pid: int) -> int:
    """Resident set size of a process [bytes] (``VmRSS`` of ``/proc/<pid>/status``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError(f"no VmRSS for pid {pid}")


def open_fds(pid: int) -> int:
    """Number of open file descriptors of a process."""
    return len(os.listdir(f"/proc/{pid}/fd"))


def cpu_seconds(pid: int) -> float:
    """User + system CPU time a process has used so far [s]."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15)
    return ticks / os.sysconf("SC_CLK_TCK")


def machine() -> dict[str, Any]:
    """What the numbers came from."""
    model = "unknown"
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return {
        "figure": "machine",
        "python": platform.python_version(),
        "cpus": os.cpu_count(),
        "cpu_model": model,
        "mujoco_gl": os.environ.get("MUJOCO_GL"),
        "load_average_1_5_15": [round(v, 2) for v in os.getloadavg()],
    }


class ServerProcess:
    """A ``pa10-servo serve`` subprocess on free loopback ports with its own data directory.

    Args:
        data_dir: the data directory (the run database goes there).
        view: start the viser live view (on a free port) as ``serve`` does by default.
        env: extra environment variables (e.g. ``PA10_SERVO_MAX_PARALLEL``).
        cpus: pin the server (and its worker processes) to these CPUs (``taskset -c``).
    """

    def __init__(
        self,
        data_dir: Path,
        *,
        view: bool = True,
        env: dict[str, str] | None = None,
        cpus: str | None = None,
    ):
        self.data_dir = data_dir
        self.port = free_port()
        self.view_port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.view_url = f"http://127.0.0.1:{self.view_port}"
        full_env = os.environ | {"PA10_SERVO_VIEW_PORT": str(self.view_port)} | (env or {})
        full_env.pop("PA10_SERVO_TOKEN", None)
        argv = [sys.executable, "-m", "server.cli", "serve", "--port", str(self.port)]
        if cpus is not None:  # the server and every process it starts (its workers)
            argv = ["taskset", "-c", cpus, *argv]
        argv += ["--data", str(data_dir), "--log-level", "warning"]
        if not view:
            argv.append("--no-view")
        data_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = data_dir.parent / "server.log"  # a pipe nobody reads could fill up
        self._log = self.log_path.open("wb")
        self.proc = subprocess.Popen(
            argv, cwd=ROOT, env=full_env, stdout=subprocess.DEVNULL, stderr=self._log
        )
        self.pid = self.proc.pid
        self._wait_up(60.0)

    def _wait_up(self, timeout_s: float) -> None:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self.proc.poll() is not None:
                self._log.close()
                err = self.log_path.read_text(errors="replace")
                raise RuntimeError(f"server exited with {self.proc.returncode}: {err}")
            try:
                if httpx.get(f"{self.url}/api/health", timeout=1.0).status_code == 200:
                    return
            except httpx.TransportError:
                time.sleep(0.1)
        self.close()
        raise RuntimeError("the server did not come up")

    def close(self) -> None:
        """Stop the server (SIGINT, then SIGKILL after 30 s)."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30.0)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=10.0)
        self._log.close()

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@contextmanager
def temp_data_dir(prefix: str) -> Iterator[Path]:
    """A fresh temporary data directory, removed afterwards."""
    root = Path(tempfile.mkdtemp(prefix=prefix))
    try:
        yield root / "data"
    finally:
        shutil.rmtree(root, ignore_errors=True)


def wait_for(cond: Callable[[], Any], timeout_s: float, what: str) -> Any:
    """Poll ``cond`` until it is truthy and return its value; RuntimeError after ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = cond()
        if value:
            return value
        time.sleep(0.1)
    raise RuntimeError(f"timed out waiting for {what}")


def wait_ended(client: httpx.Client, run_id: str, timeout_s: float) -> dict[str, Any]:
    """Poll a run until it ends; its full record."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        run: dict[str, Any] = client.get(f"/api/runs/{run_id}").json()
        if run["status"] in ENDED:
            return run
        time.sleep(0.2)
    raise RuntimeError(f"run {run_id} did not end within {timeout_s} s")


def percentiles_ms(values_s: list[float]) -> dict[str, float | int | None]:
    """Count, p50/p95/p99/max of durations given in seconds, in milliseconds."""
    if not values_s:
        return {"n": 0, "p50_ms": None, "p95_ms": None, "p99_ms": None, "max_ms": None}
    ms = 1e3 * np.asarray(values_s)
    return {
        "n": int(ms.size),
        "p50_ms": float(np.percentile(ms, 50)),
        "p95_ms": float(np.percentile(ms, 95)),
        "p99_ms": float(np.percentile(ms, 99)),
        "max_ms": float(ms.max()),
    }


class RestLoad:
    """Deadline-paced REST requests against one run from one client thread.

    Per second, at ``rate`` requests/s: 40 % GET /api/runs/{id}, 30 % GET
    /api/health, the rest GET of the newest 100 samples, except one PATCH of the
    gain per second. A request that comes back late delays the next ones; the
    rate achieved is reported.
    """

    def __init__(self, url: str, run_id: str, rate_hz: float) -> None:
        self.url, self.run_id, self.rate_hz = url, run_id, rate_hz
        self.latency_s: dict[str, list[float]] = {"run": [], "health": [], "samples": []}
        self.latency_s["patch"] = []
        self.errors: list[str] = []
        self.progress: list[tuple[float, int]] = []  #: (wall time, n_samples) seen
        self.sent = 0
        self.elapsed_s = 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="rest-load", daemon=True)

    def start(self) -> None:
        """Start the client thread."""
        self._thread.start()

    def stop(self) -> None:
        """Stop the client thread and wait for it."""
        self._stop.set()
        self._thread.join(30.0)

    def _kind(self, i: int) -> str:
        per_s = max(1, round(self.rate_hz))
        slot = i % per_s
        if slot == per_s - 1:
            return "patch"
        return ("run", "run", "health", "samples", "run", "health", "samples", "run", "health")[
            slot % 9
        ]

    def _loop(self) -> None:
        period = 1.0 / self.rate_hz
        n_samples = 0
        t0 = time.perf_counter()
        deadline = t0
        with httpx.Client(base_url=self.url, timeout=10.0) as client:
            while not self._stop.is_set():
                kind = self._kind(self.sent)
                path = f"/api/runs/{self.run_id}"
                start = time.perf_counter()
                try:
                    if kind == "run":
                        r = client.get(path)
                    elif kind == "health":
                        r = client.get("/api/health")
                    elif kind == "samples":
                        offset = max(0, n_samples - 100)
                        r = client.get(f"{path}/samples", params={"offset": offset, "limit": 100})
                    else:
                        gain = 0.05 if (self.sent // 50) % 2 else 0.06
                        r = client.patch(f"{path}/params", json={"gain": gain})
                except httpx.HTTPError as exc:
                    self.errors.append(f"{kind}: {type(exc).__name__}: {exc}")
                    r = None
                end = time.perf_counter()
                self.sent += 1
                if r is not None:
                    if r.status_code == 200:
                        self.latency_s[kind].append(end - start)
                        if kind == "run":
                            n_samples = int(r.json()["n_samples"])
                            self.progress.append((end, n_samples))
                    elif not (kind == "patch" and r.status_code == 409):  # 409: run ended
                        self.errors.append(f"{kind}: HTTP {r.status_code}")
                deadline += period
                delay = deadline - time.perf_counter()
                if delay > 0:
                    self._stop.wait(delay)
        self.elapsed_s = time.perf_counter() - t0

    def report(self) -> dict[str, Any]:
        """Latency percentiles per kind and overall, the achieved rate and the errors."""
        every = [v for values in self.latency_s.values() for v in values]
        return {
            "rest_target_rate_hz": self.rate_hz,
            "rest_achieved_rate_hz": self.sent / self.elapsed_s if self.elapsed_s else None,
            "rest_requests": self.sent,
            "rest_errors": len(self.errors),
            "rest_first_errors": self.errors[:5],
            "rest_latency_all": percentiles_ms(every),
            **{f"rest_latency_{k}": percentiles_ms(v) for k, v in self.latency_s.items()},
        }


def steady_factor_from_polls(progress: list[tuple[float, int]], period_s: float) -> float | None:
    """Real-time factor from the n_samples the client saw over the middle 80 % of the run."""
    running = [(t, n) for t, n in progress if n > 0]
    if len(running) < 10:
        return None
    a, b = running[len(running) // 10], running[-len(running) // 10 - 1]
    if b[0] <= a[0]:
        return None
    return (b[1] - a[1]) * period_s / (b[0] - a[0])


def open_browser(view_url: str, cpus: str | None = None) -> tuple[Any, Any, Any]:
    """Playwright, a headless Debian Chromium and a page on the viser view (waits for it).

    ``cpus``: pin Chromium and every process it starts to these CPUs (``taskset -c``).
    """
    from playwright.sync_api import sync_playwright

    if not CHROMIUM.exists():
        raise RuntimeError(f"needs Debian chromium at {CHROMIUM}")
    executable = CHROMIUM
    if cpus is not None:
        wrapper = Path(tempfile.mkdtemp(prefix="pa10-bench-chromium-")) / "chromium"
        wrapper.write_text(f'#!/bin/sh\nexec taskset -c {cpus} {CHROMIUM} "$@"\n')
        wrapper.chmod(0o755)
        executable = wrapper
    pw = sync_playwright().start()
    # playwright gives the browser a fresh temporary profile (no --user-data-dir allowed)
    browser = pw.chromium.launch(executable_path=str(executable), args=CHROMIUM_FLAGS)
    page = browser.new_page(viewport={"width": 1400, "height": 900})
    page.goto(view_url)
    page.get_by_text("K gain [-]").first.wait_for(timeout=60_000)
    return pw, browser, page


def bench(args: argparse.Namespace) -> dict[str, Any]:
    """One measurement: server, optional browser, realtime run, REST load."""
    server_cpus = browser_cpus = None
    if args.pin:  # the browser (and this client) on CPU 0, the server and its workers on 1
        server_cpus, browser_cpus = "1", "0"
        os.sched_setaffinity(0, {0})
    with (
        temp_data_dir("pa10-bench-live-") as data,
        ServerProcess(data, view=True, cpus=server_cpus) as srv,
    ):
        client = httpx.Client(base_url=srv.url, timeout=10.0)
        health = client.get("/api/health").json()
        if not health["view"]:
            raise RuntimeError("the server's live view did not start")
        pw = browser = page = None
        try:
            if args.browser:
                pw, browser, page = open_browser(srv.view_url, browser_cpus)
            overrides = {"pace": "realtime", "feature_source": "vision"}
            overrides |= {"duration_s": args.duration}
            created = client.post("/api/runs", json={"preset": "case3", "overrides": overrides})
            created.raise_for_status()
            run_id = created.json()["id"]
            load = RestLoad(srv.url, run_id, args.rate)
            cpu0, wall0 = cpu_seconds(srv.pid), time.perf_counter()
            load.start()
            deadline = time.monotonic() + args.duration + 60.0
            status: str = RunStatus.RUNNING
            while status not in ENDED and time.monotonic() < deadline:
                if page is not None:
                    page.wait_for_timeout(1000)  # keeps playwright's connection serviced
                else:
                    time.sleep(1.0)
                status = client.get(f"/api/runs/{run_id}").json()["status"]
            load.stop()
            cpu1, wall1 = cpu_seconds(srv.pid), time.perf_counter()
            rss = rss_bytes(srv.pid)
            run = wait_ended(client, run_id, 30.0)
        finally:
            if browser is not None:
                browser.close()
            if pw is not None:
                pw.stop()
            client.close()
    s = run["summary"] or {}
    period_s = float(run["config"]["control_period_s"])
    mean_ms = s.get("control_period_ms_mean")
    return {
        "figure": "live_timing",
        "browser": bool(args.browser),
        "pinned": bool(args.pin),
        "run_status": run["status"],
        "run_reason": run["reason"],
        "duration_s": args.duration,
        "n_samples": run["n_samples"],
        "control_period_target_ms": 1e3 * period_s,
        **{
            k: s.get(k)
            for k in (
                "control_period_ms_mean",
                "control_period_ms_p50",
                "control_period_ms_p95",
                "control_period_ms_p99",
                "control_period_ms_max",
                "cycle_wall_ms_p50",
                "cycle_wall_ms_p95",
                "cycle_wall_ms_p99",
                "cycle_wall_ms_max",
            )
        },
        "realtime_factor_whole_run": s.get("realtime_factor"),
        "realtime_factor_steady": (1e3 * period_s / mean_ms) if mean_ms else None,
        "realtime_factor_from_polls": steady_factor_from_polls(load.progress, period_s),
        "server_cpu_cores": (cpu1 - cpu0) / (wall1 - wall0),
        "server_rss_mb_end": rss / 2**20,
        **load.report(),
    }


def main() -> None:
    """Parse the options, measure, print."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--duration", type=float, default=60.0, help="run length [s]")
    parser.add_argument("--rate", type=float, default=50.0, help="REST requests per second")
    parser.add_argument(
        "--no-browser", dest="browser", action="store_false", help="no Chromium on the view"
    )
    parser.add_argument(
        "--pin",
        action="store_true",
        help="taskset: the browser and this client on CPU 0, the server and its workers on 1",
    )
    args = parser.parse_args()
    emit(**machine())
    emit(**bench(args))


if __name__ == "__main__":
    main()
