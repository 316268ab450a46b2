"""Benchmark of the simulation stack: prints one JSON line per figure (not a test).

Figures: raw ``mj_step`` rate on the PA10 scene; full control cycles per second and
real-time factor in ``projection`` and ``vision`` mode (``fast`` pace); render and
track time per frame (median, p95). Usage: ``python bench/perf.py [--cycles N]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import time

import numpy as np

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from server.sim.config import preset
from server.sim.cycle import CAMERA
from server.sim.plant import Plant
from server.sim.render import HandCameraRenderer
from server.sim.run import ServoRun
from server.sim.tracker import TemplateTracker


def emit(**fields: object) -> None:
    """Print one JSON line."""
    print(json.dumps(fields), flush=True)


def bench_mj_step(seconds: float = 2.0) -> float:
    """Raw mj_step calls per second on the PA10 scene at home."""
    import mujoco

    plant = Plant()
    m, d = plant.model, plant.data
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        for _ in range(1000):
            mujoco.mj_step(m, d)
        n += 1000
    return n / (time.perf_counter() - t0)


def bench_cycles(source: str, cycles: int) -> dict[str, float]:
    """Full control cycles per second of a fast CASE 3 run."""
    cfg = preset(
        "case3",
        {"feature_source": source, "pace": "fast", "duration_s": cycles * 0.034},
    )
    run = ServoRun(cfg, image_every=0)
    t0 = time.perf_counter()
    res = run.execute()
    wall = time.perf_counter() - t0
    n = res.rows.shape[0]
    return {
        "cycles_per_s": n / wall,
        "realtime_factor": n * cfg.control_period_s / wall,
        "status": res.status,  # type: ignore[dict-item]
    }


def bench_render_track(frames: int = 200) -> dict[str, float]:
    """Render and track time per 320×240 frame while the arm moves [ms]."""
    plant = Plant()
    renderer = HandCameraRenderer(plant.model, CAMERA, 320, 240)
    tracker = TemplateTracker()
    tracker.init(renderer.render(plant.data), np.array([159.5, 119.5]))
    render_ms, track_ms = [], []
    for k in range(frames):
        plant.command_velocity([2.0 * np.sin(k / 20), 5.0 * np.cos(k / 15)])
        plant.advance(0.034)
        t0 = time.perf_counter()
        img = renderer.render(plant.data)
        t1 = time.perf_counter()
        tracker.update(img)
        t2 = time.perf_counter()
        render_ms.append(1e3 * (t1 - t0))
        track_ms.append(1e3 * (t2 - t1))
    renderer.close()
    return {
        "render_ms_p50": float(np.median(render_ms)),
        "render_ms_p95": float(np.percentile(render_ms, 95)),
        "track_ms_p50": float(np.median(track_ms)),
        "track_ms_p95": float(np.percentile(track_ms, 95)),
    }


def main() -> None:
    """Run every figure and print it."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cycles", type=int, default=600, help="control cycles per mode")
    args = parser.parse_args()
    import os

    emit(
        figure="machine",
        python=platform.python_version(),
        cpus=os.cpu_count(),
        mujoco_gl=os.environ.get("MUJOCO_GL"),
    )
    steps = bench_mj_step()
    emit(figure="mj_step", steps_per_s=steps, sim_s_per_s=steps * 0.001)
    for source in ("projection", "vision"):
        r = bench_cycles(source, args.cycles)
        emit(
            figure="cycles",
            feature_source=source,
            **r,
            ratio_to_raw_mj_step=r["cycles_per_s"] * 34 / steps,
        )
    emit(figure="render_track_320x240", **bench_render_track())


if __name__ == "__main__":
    main()
