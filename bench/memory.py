"""Memory over a long realtime run: prints JSON lines (a benchmark, not a test).

Starts a real ``pa10-servo serve`` subprocess (with its viser view, no browser)
on a fresh data directory, starts one ``realtime`` CASE 3 ``vision`` run of
``--minutes`` minutes, and every ``--every`` seconds prints the server's RSS,
its open file descriptors and the size of the database (main file + WAL).
At the end: growth per minute of both (least-squares slope after the first
minute, and first-to-last), and database bytes per stored sample.

Usage: ``python bench/memory.py [--minutes 10] [--every 10] [--no-view]``.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from live_timing import ENDED, ServerProcess, emit, machine, open_fds, rss_bytes, temp_data_dir

from server.sim.types import RunStatus

MB = 2**20


def db_bytes(data_dir: Path) -> int:
    """Size of the run database with its WAL and shared-memory files [bytes]."""
    return sum(p.stat().st_size for p in data_dir.glob("runs.sqlite3*") if p.is_file())


def slope_per_min(t_s: list[float], values: list[float], skip_s: float) -> float | None:
    """Least-squares growth per minute of ``values`` over samples taken after ``skip_s``."""
    pts = [(t, v) for t, v in zip(t_s, values, strict=True) if t >= skip_s]
    if len(pts) < 3:
        return None
    t, v = np.array(pts).T
    return float(np.polyfit(t / 60.0, v, 1)[0])


def after_first_minute(t_s: list[float], values: list[float]) -> float | None:
    """Growth per minute from the first sample at or after 60 s to the last sample."""
    later = [i for i, t in enumerate(t_s) if t >= 60.0]
    if len(later) < 2:
        return None
    i, j = later[0], later[-1]
    return (values[j] - values[i]) / ((t_s[j] - t_s[i]) / 60.0)


def main() -> None:
    """Parse the options, run, sample, print."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--minutes", type=float, default=10.0, help="run length [min]")
    parser.add_argument("--every", type=float, default=10.0, help="sampling interval [s]")
    parser.add_argument("--no-view", dest="view", action="store_false", help="no viser view")
    args = parser.parse_args()
    emit(**machine())
    duration_s = 60.0 * args.minutes
    t: list[float] = []
    rss: list[float] = []
    db: list[float] = []
    fds: list[int] = []
    with (
        temp_data_dir("pa10-bench-mem-") as data,
        ServerProcess(data, view=args.view) as srv,
        httpx.Client(base_url=srv.url, timeout=10.0) as client,
    ):
        rss_idle = rss_bytes(srv.pid)
        overrides = {"pace": "realtime", "feature_source": "vision", "duration_s": duration_s}
        created = client.post("/api/runs", json={"preset": "case3", "overrides": overrides})
        created.raise_for_status()
        run_id = created.json()["id"]
        t0 = time.monotonic()
        status: str = RunStatus.RUNNING
        run: dict[str, Any] = {}
        while True:
            run = client.get(f"/api/runs/{run_id}").json()
            status = run["status"]
            now = time.monotonic() - t0
            t.append(now)
            rss.append(rss_bytes(srv.pid) / MB)
            db.append(db_bytes(data) / MB)
            fds.append(open_fds(srv.pid))
            emit(
                figure="memory_sample",
                t_s=round(now, 1),
                status=status,
                n_samples=run["n_samples"],
                rss_mb=round(rss[-1], 2),
                db_mb=round(db[-1], 3),
                open_fds=fds[-1],
            )
            if status in ENDED:
                break
            next_t = len(t) * args.every
            time.sleep(max(0.0, next_t - (time.monotonic() - t0)))
            if time.monotonic() - t0 > duration_s + 120.0:
                raise RuntimeError("the run did not end in time")
    emit(
        figure="memory",
        view=bool(args.view),
        minutes=args.minutes,
        run_status=status,
        n_samples=run.get("n_samples"),
        rss_mb_idle=rss_idle / MB,
        rss_mb_first=rss[0],
        rss_mb_last=rss[-1],
        rss_mb_max=max(rss),
        rss_mb_per_min_fit_after_1min=slope_per_min(t, rss, 60.0),
        rss_mb_per_min_after_1min_to_last=after_first_minute(t, rss),
        db_mb_last=db[-1],
        db_mb_per_min_fit=slope_per_min(t, db, 0.0),
        db_bytes_per_sample=(db[-1] * MB / run["n_samples"]) if run.get("n_samples") else None,
        open_fds_first=fds[0],
        open_fds_last=fds[-1],
        open_fds_max=max(fds),
    )


if __name__ == "__main__":
    main()
