"""GET /api/runs on a store of many ended runs: prints JSON lines (a benchmark, not a test).

Stores ``--runs`` ended runs (default 1,000; the presets' configs in turn, each with the
summary of a real 1 s projection run of its preset) in a fresh temporary database, then
asks the runs router, in process (FastAPI's TestClient; no worker, no view), for pages of
``--limit`` runs (default 100 and 1,000) ``--repeats`` times each, after one first request
that fills the per-process cache of validated configs and summaries. It prints per page
size the wall time and this process's CPU time per request [ms] (median and the best
repeat) and the same for ``RunStore.list_runs`` alone (the store's share of it).

Usage: ``python bench/list_runs.py [--runs 1000] [--limit 100 1000] [--repeats 30]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from fastapi import FastAPI
from fastapi.testclient import TestClient

from server.api.errors import install_error_handlers
from server.api.routes import runs
from server.sim.config import preset
from server.sim.run import ServoRun
from server.store import RunStore

PRESETS = ("case1", "case2", "case3", "arm7_pose")


def emit(**fields: object) -> None:
    """Print one JSON line."""
    print(json.dumps(fields), flush=True)


def timed(call: Callable[[], object], repeats: int) -> dict[str, float]:
    """Wall and CPU time of ``call()`` per call [ms]: median and best of ``repeats``."""
    wall, cpu = [], []
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        call()
        cpu.append((time.process_time() - c0) * 1e3)
        wall.append((time.perf_counter() - w0) * 1e3)
    return {
        "wall_ms_median": round(statistics.median(wall), 3),
        "wall_ms_best": round(min(wall), 3),
        "cpu_ms_median": round(statistics.median(cpu), 3),
        "cpu_ms_best": round(min(cpu), 3),
    }


class _Ended:
    """The manager's part GET /api/runs asks about: every stored run here has ended."""

    def is_active(self, run_id: str) -> bool:
        return False

    def ended_unstored(self, run_id: str) -> None:
        return None


def fill(store: RunStore, n_runs: int) -> None:
    """``n_runs`` ended runs with real configs and summaries (the presets in turn)."""
    made: list[tuple[str, dict[str, Any], dict[str, Any]]] = []
    for name in PRESETS:
        config = preset(name, {"feature_source": "projection", "duration_s": 1.0})
        summary = ServoRun(config, image_every=0).execute().summary
        made.append((name, config.model_dump(mode="json"), summary.model_dump(mode="json")))
    for i in range(n_runs):
        name, config, summary = made[i % len(made)]
        run_id = store.create_run(config, preset=name, status="running")
        store.finish_run(run_id, "finished", None, summary)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1000)
    parser.add_argument("--limit", type=int, nargs="+", default=[100, 1000])
    parser.add_argument("--repeats", type=int, default=30)
    args = parser.parse_args()
    emit(figure="load_average_1_5_15", value=[round(x, 2) for x in os.getloadavg()])
    with tempfile.TemporaryDirectory(prefix="pa10-list-runs-") as tmp:
        store = RunStore(Path(tmp) / "runs.sqlite")
        fill(store, args.runs)
        app = FastAPI()
        app.state.store, app.state.manager = store, _Ended()
        install_error_handlers(app)
        app.include_router(runs.router, prefix="/api")
        with TestClient(app) as client:
            for limit in args.limit:
                url = f"/api/runs?limit={limit}"
                first = client.get(url)
                assert first.status_code == 200, first.text
                n = len(first.json()["runs"])
                emit(
                    figure="get_runs",
                    limit=limit,
                    runs_listed=n,
                    body_bytes=len(first.content),
                    **timed(lambda url=url: client.get(url), args.repeats),
                )
                emit(
                    figure="store_list_runs",
                    limit=limit,
                    **timed(lambda limit=limit: store.list_runs(limit=limit), args.repeats),
                )
        store.close()
    emit(figure="load_average_1_5_15", value=[round(x, 2) for x in os.getloadavg()])


if __name__ == "__main__":
    main()
