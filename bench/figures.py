"""Draw + PNG-encode time of each run figure for a 1×2 and a 6×7 run (a benchmark, not a test).

Makes two finished runs in projection mode with the library's own run API (``case3``: 1
feature × 2 joints, ``arm7_pose``: 6 features × 7 joints, each for ``--duration`` s at fast
pace), then draws every figure kind of each at its default size (``figure_size_px``)
``--repeats`` times with :func:`server.figures.render`, the function the server's figure
processes call. One JSON line per (run, kind): the median (and least) wall time [ms] and CPU
time of this process [ms] of a render (build the Figure, draw, encode the PNG), the PNG's
size [px] and bytes, and ``--compare`` adds the comparison figure of the 1×2 run with itself
shifted (two runs overlaid). The first line is the machine with its load average (a loaded
machine stretches the wall clock; the CPU time is what compares there).

``--out DIR`` also writes each PNG (``<run>_<kind>.png``) to look at.

``--route`` instead times GET /api/runs/{id}/figures/{kind}.png (a bare app with the figures
router, its draw process warmed up, the figure and rows caches dropped before each request)
for each run stretched to ``--cycles`` stored cycles (its rows over and over, k and t
continuous, one torque peak at a cycle no stride reaches; stored with the store API in a
temporary database), with the route's loader as it is (``reduce``: the batches streamed
into buckets, ``server.figure_rows``) and as it was (``stride``: every n-th row in SQL): per
run and loader the load time [ms] and the rows and bytes it holds, whether the torque peak
reached the figure, then per kind the route's wall time [ms] (load, draw in the figure
process, PNG).

Usage: ``python bench/figures.py [--repeats 5] [--duration 12] [--out DIR]``,
``python bench/figures.py --route [--cycles 200000] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import math
import os
import statistics
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from fastapi import FastAPI
from fastapi.testclient import TestClient
from live_timing import emit, machine

import server.api.routes.figures as figures_route
from server.figure_rows import MAX_FIGURE_ROWS
from server.figures import FIGURE_KINDS, RunSeries, figure_size_px, render, run_label
from server.sim.config import preset
from server.sim.run import ServoRun
from server.store import RunStore

RUNS = {"1x2": "case3", "6x7": "arm7_pose"}
"""Label → preset of the benchmarked runs."""


def _series(name: str, duration_s: float) -> RunSeries:
    config = preset(name, {"feature_source": "projection", "duration_s": duration_s})
    result = ServoRun(config, image_every=0).execute()
    return RunSeries(
        columns=list(result.columns),
        rows=np.asarray(result.rows, dtype=np.float64),
        config=config.model_dump(mode="json"),
        label=name,
        summary=result.summary.model_dump(mode="json"),
    )


def _time(kind: str, runs: list[RunSeries], repeats: int) -> tuple[list[float], list[float], bytes]:
    wall, cpu = [], []
    png = b""
    for _ in range(repeats):
        w0, c0 = time.perf_counter(), time.process_time()
        png = render(kind, runs)
        wall.append(time.perf_counter() - w0)
        cpu.append(time.process_time() - c0)
    return wall, cpu, png


def bench(args: argparse.Namespace) -> None:
    emit(**machine())
    series = {label: _series(name, args.duration) for label, name in RUNS.items()}
    cases: list[tuple[str, list[RunSeries]]] = [(label, [s]) for label, s in series.items()]
    if args.compare:
        one = series["1x2"]
        shifted = RunSeries(one.columns, one.rows * 1.01, one.config, label="shifted")
        cases.append(("1x2_compare", [one, shifted]))
    render("error", cases[0][1])  # first render loads fonts and caches: not measured
    if args.out:
        args.out.mkdir(parents=True, exist_ok=True)
    for label, runs in cases:
        m, n = runs[0].n_features(), len(runs[0].active_joints())
        for kind in args.kinds:
            wall, cpu, png = _time(kind, runs, args.repeats)
            if args.out:
                (args.out / f"{label}_{kind}.png").write_bytes(png)
            line: dict[str, Any] = {
                "figure": "render",
                "run": label,
                "samples": int(runs[0].rows.shape[0]),
                "kind": kind,
                "size_px": list(figure_size_px(kind, m, n, n_runs=len(runs))),
                "wall_ms_median": round(1e3 * statistics.median(wall), 1),
                "wall_ms_min": round(1e3 * min(wall), 1),
                "cpu_ms_median": round(1e3 * statistics.median(cpu), 1),
                "cpu_ms_min": round(1e3 * min(cpu), 1),
                "png_bytes": len(png),
                "load_average_1": round(os.getloadavg()[0], 2),
            }
            emit(**line)


PEAK_NM = 987.5
"""The stretched runs' one-cycle torque peak [N·m] (W2's, or the last active joint's)."""


def _store_long(store: RunStore, series: RunSeries, cycles: int) -> tuple[str, str]:
    """``series`` stretched to ``cycles`` stored cycles, ended: (run id, peaked column)."""
    columns = list(series.columns)
    config = series.config_dict()
    run_id = store.create_run(config, preset=series.label, status="running")
    store.set_columns(run_id, columns)
    peaked = f"tau_{series.active_joints()[-1]}_Nm"
    peak_k = cycles // 2 + 7  # 7 cycles off any multiple of a stride of 10 or 50
    k, t = columns.index("k"), columns.index("t_s")
    for k0 in range(0, cycles, 10_000):
        idx = np.arange(k0, min(cycles, k0 + 10_000))
        rows = series.rows[idx % series.rows.shape[0]]
        rows[:, k], rows[:, t] = idx, 0.034 * idx
        if k0 <= peak_k < k0 + idx.size:
            rows[peak_k - k0, columns.index(peaked)] = PEAK_NM
        store.append_samples(run_id, k0, rows)
    store.finish_run(run_id, "finished", summary=series.summary)
    return run_id, peaked


def _stride_series(store: RunStore, run_id: str, kept: Any = None) -> RunSeries:
    """The route's loader before: every n-th row in SQL, at most MAX_FIGURE_ROWS of them
    (read for every figure: ``kept`` is not used)."""
    run = store.get_run(run_id)
    assert run is not None
    stride = max(1, math.ceil(run.n_samples / MAX_FIGURE_ROWS))
    columns, rows = store.samples(run_id, stride=stride)
    label = run_label(run.id, run.preset, run.config)
    return RunSeries(columns, rows, run.config, label, run.summary)


LOADERS: dict[str, Callable[..., RunSeries]] = {
    "reduce": figures_route._series,
    "stride": _stride_series,
}


def bench_route(args: argparse.Namespace) -> None:
    emit(**machine())
    with tempfile.TemporaryDirectory() as tmp:
        store = RunStore(Path(tmp) / "runs.sqlite3")
        runs = {}
        for label, name in RUNS.items():
            w0 = time.perf_counter()
            runs[label] = _store_long(store, _series(name, args.duration), args.cycles)
            emit(stored=label, cycles=args.cycles, s=round(time.perf_counter() - w0, 1))
        app = FastAPI()
        app.state.store = store
        app.include_router(figures_route.router)
        with TestClient(app) as client:
            client.get(f"/api/runs/{runs['1x2'][0]}/figures/error.png")  # the draw process
            for label, (run_id, peaked) in runs.items():
                _loads(args, store, label, run_id, peaked)
                _routes(args, client, app.state.figures, label, run_id)
        store.close()


def _loads(args: argparse.Namespace, store: RunStore, label: str, run_id: str, peaked: str) -> None:
    """Each loader's load time of one run, the loaders interleaved (the same load on both)."""
    wall: dict[str, list[float]] = {name: [] for name in LOADERS}
    cpu: dict[str, list[float]] = {name: [] for name in LOADERS}
    held: dict[str, RunSeries] = {}
    for _ in range(args.repeats):
        for name, load in LOADERS.items():
            w0, c0 = time.perf_counter(), time.process_time()
            held[name] = load(store, run_id)
            wall[name].append(time.perf_counter() - w0)
            cpu[name].append(time.process_time() - c0)
    for name, series in held.items():
        shown = series.column(peaked)
        emit(
            route="load",
            run=label,
            loader=name,
            cycles=args.cycles,
            rows_held=int(series.rows.shape[0]),
            mb_held=round(series.rows.nbytes / 1e6, 1),
            peak_shown=bool(shown is not None and PEAK_NM in shown),
            peak_bar_Nm=(series.torque_Nm().get(series.active_joints()[-1]) or (0.0, 0.0))[1],
            load_ms_median=round(1e3 * statistics.median(wall[name]), 1),
            load_cpu_ms_median=round(1e3 * statistics.median(cpu[name]), 1),
            load_cpu_ms_min=round(1e3 * min(cpu[name]), 1),
            load_average_1=round(os.getloadavg()[0], 2),
        )


def _routes(
    args: argparse.Namespace, client: TestClient, service: Any, label: str, run_id: str
) -> None:
    """Each kind's route time of one run with either loader, interleaved, caches dropped."""
    original = figures_route._series
    try:
        for kind in args.kinds:
            times: dict[str, list[float]] = {name: [] for name in LOADERS}
            sizes: dict[str, int] = {}
            for _ in range(args.repeats):
                for name, load in LOADERS.items():
                    figures_route._series = load  # the route's loader for this request
                    service.forget(run_id)  # its PNGs and rows: each request reads the run
                    w0 = time.perf_counter()
                    r = client.get(f"/api/runs/{run_id}/figures/{kind}.png")
                    times[name].append(time.perf_counter() - w0)
                    assert r.status_code == 200, r.text
                    sizes[name] = len(r.content)
            for name, wall in times.items():
                emit(
                    route=kind,
                    run=label,
                    loader=name,
                    wall_ms_median=round(1e3 * statistics.median(wall), 1),
                    wall_ms_min=round(1e3 * min(wall), 1),
                    png_bytes=sizes[name],
                    load_average_1=round(os.getloadavg()[0], 2),
                )
    finally:
        figures_route._series = original


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="renders per figure")
    parser.add_argument("--duration", type=float, default=12.0, help="run length [s]")
    parser.add_argument("--kinds", nargs="+", default=list(FIGURE_KINDS), choices=FIGURE_KINDS)
    parser.add_argument("--compare", action="store_true", help="also a 2-run comparison")
    parser.add_argument("--out", type=Path, default=None, help="write the PNGs here")
    parser.add_argument("--route", action="store_true", help="time the route on long runs")
    parser.add_argument("--cycles", type=int, default=200_000, help="--route: stored cycles")
    args = parser.parse_args()
    if args.route:
        bench_route(args)
    else:
        bench(args)


if __name__ == "__main__":
    main()
