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

Usage: ``python bench/figures.py [--repeats 5] [--duration 12] [--out DIR]``.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
from live_timing import emit, machine

from server.figures import FIGURE_KINDS, RunSeries, figure_size_px, render
from server.sim.config import preset
from server.sim.run import ServoRun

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--repeats", type=int, default=5, help="renders per figure")
    parser.add_argument("--duration", type=float, default=12.0, help="run length [s]")
    parser.add_argument("--kinds", nargs="+", default=list(FIGURE_KINDS), choices=FIGURE_KINDS)
    parser.add_argument("--compare", action="store_true", help="also a 2-run comparison")
    parser.add_argument("--out", type=Path, default=None, help="write the PNGs here")
    bench(parser.parse_args())


if __name__ == "__main__":
    main()
