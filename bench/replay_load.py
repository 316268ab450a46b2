"""Loading a long stored run into the live view's replay: time, memory, peaks (a benchmark).

Stores one 12 s ``arm7_pose`` run (6 features × 7 joints, projection mode) stretched to
``--cycles`` stored cycles (default 200,000: the server's ``max_samples``) with one
987.5 N·m torque peak at a cycle no stride reaches (``bench/figures.py --route``'s run),
then loads it for replay the way a browser's *Replay this run* does, in a fresh
interpreter for each load (its memory is its own): the posture track (every k-th cycle,
at most 20,000 rows) and the plots' rows, as the replay does it now (``one_read``:
:func:`server.view.replay.load_replay`, every stored row streamed once from the store,
the track's rows kept, all of them reduced into buckets of first/lowest/highest/last
value) and as it did before (``nth``: the track read with its stride in SQL, the plots
600 evenly spaced rows of the track, each made a snapshot), interleaved. One JSON line
per load: wall and CPU time [ms], the interpreter's peak resident set over its resident
set before the load (``VmHWM`` reset through ``/proc/self/clear_refs``) and what stays
held [MB], the rows held and whether the torque peak is in the plots' data. The first line
is the machine with its load average (a loaded machine stretches the wall clock; compare
the CPU time).

Usage: ``python bench/replay_load.py [--cycles 200000] [--repeats 3]``.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from figures import PEAK_NM, _series, _store_long
from live_timing import emit, machine

from server.sim.plant import DEFAULT_SCENE
from server.store import RunStore
from server.view.plots import PlotLayout
from server.view.replay import PLOT_POINTS, load_replay
from server.view.stored import StoredRun, load_stored_run

LOADERS = ("one_read", "nth")
"""The loads compared: as it is (`load_replay`: one read, M4 buckets) and as it was (the
posture track read with its stride in SQL, the plots every n-th row of it)."""


def _nth_plot_rows(
    run: StoredRun, model: mujoco.MjModel, home_qpos: np.ndarray
) -> tuple[PlotLayout, np.ndarray, np.ndarray]:
    """The replay's plot rows before: `PLOT_POINTS` evenly spaced rows of the posture
    track, each made a snapshot and its plot row."""
    idx = np.unique(np.linspace(0, run.n - 1, min(run.n, PLOT_POINTS)).round().astype(int))
    layout = PlotLayout.of(run.snapshot(0, model, home_qpos))
    rows = np.vstack([layout.row(run.snapshot(int(i), model, home_qpos)) for i in idx])
    return layout, run.t_s[idx].copy(), rows


def _status_kb(key: str) -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {key} in /proc/self/status")


def measure(db: Path, run_id: str, loader: str) -> dict[str, Any]:
    """One replay load of ``run_id`` in this interpreter: times, memory, the peak."""
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_SCENE))
    home = model.key("home").qpos.copy()
    store = RunStore(db)
    store.get_run(run_id)  # the connection opened before the baseline
    Path("/proc/self/clear_refs").write_text("5")  # VmHWM := VmRSS
    base_kb = _status_kb("VmRSS")
    w0, c0 = time.perf_counter(), time.process_time()
    if loader == "one_read":
        run, layout, t, rows = load_replay(store, run_id, model, home)
    else:
        run = load_stored_run(store, run_id)
        layout, t, rows = _nth_plot_rows(run, model, home)
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    peak_kb, held_kb = _status_kb("VmHWM"), _status_kb("VmRSS")
    cols = layout.columns()
    tau = rows[:, [i for c, i in cols.items() if c.startswith("tau_")]]
    store.close()
    return {
        "loader": loader,
        "track_rows": run.n,
        "track_mb": round(run.table.rows.nbytes / 1e6, 1),
        "plot_rows": int(rows.shape[0]),
        "plot_mb": round((rows.nbytes + t.nbytes) / 1e6, 2),
        "peak_in_plots": bool(np.any(tau == PEAK_NM)),
        "load_ms": round(1e3 * wall, 1),
        "load_cpu_ms": round(1e3 * cpu, 1),
        "peak_rss_over_base_mb": round((peak_kb - base_kb) / 1024, 1),
        "held_rss_over_base_mb": round((held_kb - base_kb) / 1024, 1),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--cycles", type=int, default=200_000, help="stored cycles")
    parser.add_argument("--repeats", type=int, default=3, help="loads per loader")
    parser.add_argument("--duration", type=float, default=12.0, help="the run's own length [s]")
    parser.add_argument(
        "--measure", nargs=3, metavar=("DB", "RUN_ID", "LOADER"), help=argparse.SUPPRESS
    )
    args = parser.parse_args()
    if args.measure:
        db, run_id, loader = args.measure
        print(json.dumps(measure(Path(db), run_id, loader)), flush=True)
        return
    emit(**machine())
    with tempfile.TemporaryDirectory() as tmp:
        db = Path(tmp) / "runs.sqlite3"
        w0 = time.perf_counter()
        with RunStore(db) as store:
            run_id, _ = _store_long(store, _series("arm7_pose", args.duration), args.cycles)
        emit(stored="6x7", cycles=args.cycles, s=round(time.perf_counter() - w0, 1))
        here = Path(__file__).resolve().parent
        for _ in range(args.repeats):
            for loader in LOADERS:  # interleaved: the same load on both
                out = subprocess.run(
                    [sys.executable, str(Path(__file__)), "--measure", str(db), run_id, loader],
                    check=True,
                    capture_output=True,
                    text=True,
                    cwd=here,
                    env={**os.environ, "PYTHONPATH": str(here)},
                )
                emit(**json.loads(out.stdout), load_average_1=round(os.getloadavg()[0], 2))


if __name__ == "__main__":
    main()
