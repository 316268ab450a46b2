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

``--variants before after`` draws each figure both ways, interleaved render by render: as
``server.figures`` draws now (``after``) and without its per-process string cache and
paused garbage collector (``before``: Agg's own canvas, the collector left running). The
``after`` lines add ``cpu_ms_cold``: the first render of the figure with the string cache
emptied (a figure whose strings the process has not drawn yet).

``--stretch N`` draws the runs stretched to N cycles and reduced as the route reduces a
long run (``server.figure_rows``: 4000 rows; ``samples`` is then the rows drawn).

``--out DIR`` also writes each PNG (``<run>_<kind>.png``) to look at.

``--route`` instead times GET /api/runs/{id}/figures/{kind}.png (a bare app with the figures
router, its draw process warmed up, the figure and rows caches dropped before each request)
for each run stretched to ``--cycles`` stored cycles (its rows over and over, k and t
continuous, one torque peak at a cycle no stride reaches; stored with the store API in a
temporary database), with the route's loader as it is (``reduce``: the batches streamed
into buckets, ``server.figure_rows``) and as it was (``stride``: every n-th row in SQL): per
run and loader the load time [ms] and the rows and bytes it holds, whether the torque peak
reached the figure, then per kind the route's wall time [ms] (load, draw in the figure
process, PNG). Last, per run, a run page: its four figures requested one after the other
with the caches emptied first, the run's reduced rows kept between them (``kept``, as the
route does) or dropped before each figure (``read each``, as before the rows cache): the
page's wall time [ms], the CPU of this process (the loads) and of the figure process (the
draws) [ms], and the store reads. ``--page`` measures only the pages.

Usage: ``python bench/figures.py [--repeats 5] [--duration 12] [--variants before after]
[--out DIR]``, ``python bench/figures.py --route [--page] [--cycles 200000] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import contextlib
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
from matplotlib.backends.backend_agg import FigureCanvasAgg

import server.api.routes.figures as figures_route
import server.figures as figures_module
from server.figure_rows import MAX_FIGURE_ROWS, reduce_batches, totals_columns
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


_AFTER = (figures_module._Canvas, figures_module._gc_paused)
VARIANTS = ("before", "after")
"""How a figure is drawn: ``after`` as ``server.figures`` does, ``before`` with Agg's own
canvas (each string laid out at each draw) and the garbage collector left running."""


def _variant(name: str) -> None:
    """Draw the next figures as variant ``name`` (:data:`VARIANTS`)."""
    after = name == "after"
    figures_module._Canvas = _AFTER[0] if after else FigureCanvasAgg  # type: ignore[misc,assignment]
    figures_module._gc_paused = _AFTER[1] if after else contextlib.nullcontext  # type: ignore[assignment]


def _forget_strings() -> None:
    figures_module._glyphs.cache_clear()
    figures_module._metrics.cache_clear()


def _time(
    kind: str, runs: list[RunSeries], repeats: int, variants: list[str]
) -> tuple[dict[str, list[float]], dict[str, list[float]], float | None, bytes]:
    """Each variant's wall and CPU times [s] of ``repeats`` renders, interleaved; the CPU
    time of the first ``after`` render with no strings kept; the last PNG."""
    wall: dict[str, list[float]] = {v: [] for v in variants}
    cpu: dict[str, list[float]] = {v: [] for v in variants}
    cold: float | None = None
    png = b""
    _forget_strings()
    for _ in range(repeats):
        for v in variants:
            _variant(v)
            w0, c0 = time.perf_counter(), time.process_time()
            png = render(kind, runs)
            wall[v].append(time.perf_counter() - w0)
            cpu[v].append(time.process_time() - c0)
            if v == "after" and cold is None:
                cold = cpu[v][-1]
    _variant("after")
    return wall, cpu, cold, png


def bench(args: argparse.Namespace) -> None:
    emit(**machine())
    series = {label: _series(name, args.duration) for label, name in RUNS.items()}
    if args.stretch:
        series = {label: _stretched(s, args.stretch) for label, s in series.items()}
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
            walls, cpus, cold, png = _time(kind, runs, args.repeats, args.variants)
            if args.out:
                (args.out / f"{label}_{kind}.png").write_bytes(png)
            for variant in args.variants:
                wall, cpu = walls[variant], cpus[variant]
                line: dict[str, Any] = {
                    "figure": "render",
                    "variant": variant,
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
                if variant == "after" and cold is not None:
                    line["cpu_ms_cold"] = round(1e3 * cold, 1)
                emit(**line)


def _stretched(series: RunSeries, cycles: int) -> RunSeries:
    """``series`` stretched to ``cycles`` cycles (its rows over and over, k and t
    continuous) and reduced as the route reduces a long run (``reduce_batches``)."""
    columns = list(series.columns)
    k, t = columns.index("k"), columns.index("t_s")

    def batches() -> Any:
        for k0 in range(0, cycles, 2000):
            idx = np.arange(k0, min(cycles, k0 + 2000))
            rows = series.rows[idx % series.rows.shape[0]]
            rows[:, k], rows[:, t] = idx, 0.034 * idx
            yield rows

    found = reduce_batches(columns, batches(), cycles, sum_columns=totals_columns(columns))
    return RunSeries(columns, found.rows, series.config, series.label, series.summary, found.totals)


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
                if not args.page:
                    _loads(args, store, label, run_id, peaked)
                    _routes(args, client, app.state.figures, label, run_id)
                _pages(args, client, store, app.state.figures, label, run_id)
        store.close()


def _children_cpu_s(service: Any) -> float | None:
    """CPU time the figure service's draw processes have used [s] (Linux), or None."""
    pool = getattr(service, "_draw_pool", None)
    pids = list(getattr(pool, "_processes", {}) or {})
    total = 0.0
    try:
        for pid in pids:
            fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
            total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, ValueError, IndexError):
        return None
    return total if pids else None


def _pages(
    args: argparse.Namespace,
    client: TestClient,
    store: RunStore,
    service: Any,
    label: str,
    run_id: str,
) -> None:
    """A run page's four figures in a row, its rows kept between them or read for each
    (the caches emptied first), interleaved: wall, this process's and the draw process's
    CPU, store reads."""
    reads: list[str] = []
    iterate = store.iter_sample_batches

    def counted(run: str, batch: int = 2000) -> Any:
        reads.append(run)
        return iterate(run, batch)

    store.iter_sample_batches = counted  # type: ignore[assignment]
    ways = ("kept", "read each")
    got: dict[str, dict[str, list[float]]] = {w: {} for w in ways}
    try:
        for _ in range(args.repeats):
            for way in ways:
                service.forget(run_id)
                reads.clear()
                w0, c0, d0 = time.perf_counter(), time.process_time(), _children_cpu_s(service)
                for kind in FIGURE_KINDS:
                    if way == "read each":
                        service.forget(run_id)
                    r = client.get(f"/api/runs/{run_id}/figures/{kind}.png")
                    assert r.status_code == 200, r.text
                d1 = _children_cpu_s(service)
                sample = {
                    "wall": time.perf_counter() - w0,
                    "cpu": time.process_time() - c0,
                    "draw_cpu": d1 - d0 if d0 is not None and d1 is not None else math.nan,
                    "reads": float(len(reads)),
                }
                for key, value in sample.items():
                    got[way].setdefault(key, []).append(value)
    finally:
        store.iter_sample_batches = iterate  # type: ignore[method-assign]
    for way, values in got.items():
        emit(
            page=label,
            rows=way,
            cycles=args.cycles,
            store_reads=int(values["reads"][-1]),
            wall_ms_median=round(1e3 * statistics.median(values["wall"]), 1),
            cpu_ms_median=round(1e3 * statistics.median(values["cpu"]), 1),
            cpu_ms_min=round(1e3 * min(values["cpu"]), 1),
            draw_cpu_ms_median=round(1e3 * statistics.median(values["draw_cpu"]), 1),
            load_average_1=round(os.getloadavg()[0], 2),
        )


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
    parser.add_argument("--page", action="store_true", help="--route: only the run pages")
    parser.add_argument(
        "--stretch", type=int, default=0, help="draw the runs stretched to this many cycles"
    )
    parser.add_argument(
        "--variants", nargs="+", default=["after"], choices=VARIANTS, help="how to draw"
    )
    args = parser.parse_args()
    if args.route:
        bench_route(args)
    else:
        bench(args)


if __name__ == "__main__":
    main()
