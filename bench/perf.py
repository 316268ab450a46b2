"""Benchmark of the control cycle against its bounds: one JSON line per figure (not a test).

From one process in one run:

- ``bound``: the raw bounds of a cycle at fast pace, with nothing of pa10-servo's own
  bookkeeping: ``physics`` (34 ``mj_step`` of 1 ms per cycle on the PA10 scene),
  ``physics+render`` (and one 320×240 hand-camera frame per cycle, the renderer a vision
  run uses) and ``physics+render+track`` (and the template tracker on that frame, as in
  a vision run);
- ``run``: pa10-servo's CASE 3 at fast pace, ``projection`` and ``vision``, on kept
  resources (the compiled model and renderer, as in a worker), from the end of its first
  cycle to the end of its last, each with its ratio to its bound (projection to
  ``physics``, vision to ``physics+render+track``); ``wiring`` ``bare`` (no hook, no
  image, as a study's or the CLI's run) and ``worker`` (wired as a worker wires a
  server's run: its messages, its snapshots published every 10 ms, the hand image every
  2nd cycle);
- ``controller``: the time of one ``Method.step`` of each control method (estimator
  update, Φ, weighted pseudo-inverse: what core/ does per cycle) for a 1×2 and a 6×7
  problem [µs];
- ``machine`` (first) and ``load_average`` (first and last line): the 1, 5 and 15 minute
  load averages, since a loaded machine slows every figure.

Every rate is given per second of wall time (``cycles_per_s``, what the targets are
about) and per second of this process's CPU time (``cycles_per_cpu_s``, all its threads,
llvmpipe's render threads too): on a loaded machine the process waits for a core between
its slices, which the wall clock counts and the CPU clock does not, so the CPU ratios are
the ones to compare under load.

Usage: ``python bench/perf.py [--cycles 1500] [--repeats 3]``. Each figure is the best
(largest rate, smallest time) of ``--repeats`` measurements, which is the least disturbed
by other work on the machine.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import platform
import time

import numpy as np

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)

# isort: split
import mujoco

from core import Method, Observation, make_method
from server.sim.camera import project_point
from server.sim.config import preset
from server.sim.cycle import CAMERA, TARGET_SITE, method_settings
from server.sim.plant import Plant
from server.sim.render import HandCameraRenderer
from server.sim.resources import SimResources
from server.sim.run import ServoRun
from server.sim.tracker import TemplateTracker
from server.workers.pool import DEFAULT_SLOT_CAPACITY
from server.workers.process import RunJob, prepare_job
from server.workers.slot import SlotPair

PERIOD_S = 0.034
"""Control period of CASE 3 [s]: 34 physics steps of 1 ms."""


def emit(**fields: object) -> None:
    """Print one JSON line."""
    print(json.dumps(fields), flush=True)


def load_average() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(v, 2) for v in os.getloadavg()]


def _clocks() -> tuple[float, float]:
    """(wall, CPU of this process: every thread, llvmpipe's render threads too) [s]."""
    return time.perf_counter(), time.process_time()


def _rates(cycles: int, start: tuple[float, float], end: tuple[float, float]) -> dict[str, float]:
    wall, cpu = end[0] - start[0], end[1] - start[1]
    return {"cycles_per_s": cycles / wall, "cycles_per_cpu_s": cycles / cpu if cpu > 0 else 0.0}


def bound_rates(cycles: int, *, render: bool, track: bool) -> dict[str, float]:
    """Cycles per second of the bare loop: 34 mj_step [+ render] [+ track] per cycle.

    The arm moves as in a run (its two CASE 3 joints driven by a slow sine), so the frames
    change and the tracker follows the marker.
    """
    cfg = preset("case3")
    plant = Plant(timestep_s=cfg.physics_timestep_s, active_joints=cfg.active_joints)
    m, d = plant.model, plant.data
    steps = round(PERIOD_S / cfg.physics_timestep_s)
    renderer = tracker = None
    if render:
        renderer = HandCameraRenderer(
            m, CAMERA, cfg.image_width_px, cfg.image_height_px, msaa=cfg.multisample
        )
        renderer.render(d)  # the first frame is slow
    if track:
        assert renderer is not None
        t = cfg.tracker
        tracker = TemplateTracker(t.template_size_px, t.search_margin_px, t.lost_threshold)
        sid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, TARGET_SITE)
        w, h = cfg.image_width_px, cfg.image_height_px
        centre = project_point(m, d, CAMERA, d.site_xpos[sid], w, h)
        tracker.init(renderer.render(d), centre)
    qdot = [np.radians(0.5 * np.sin(k / 40.0)) for k in range(cycles)]
    start = _clocks()
    for k in range(cycles):
        d.ctrl[1] = qdot[k]
        d.ctrl[5] = -qdot[k]
        mujoco.mj_step(m, d, nstep=steps)
        if renderer is not None:
            image = renderer.render(d)
            if tracker is not None:
                tracker.update(image)
    end = _clocks()
    if renderer is not None:
        renderer.close()
    return _rates(cycles, start, end)


def run_rates(
    source: str, cycles: int, resources: SimResources, *, worker: bool = False
) -> dict[str, object]:
    """A fast CASE 3 run on kept resources (as in a worker): cycles per second of wall and
    of CPU time, from the end of its first cycle to the end of its last.

    ``worker``: wired as a worker wires a server's run (``prepare_job``: its messages, its
    snapshots published to shared slots every 10 ms, the hand image every 2nd
    cycle as the server's default ``image_every``); else bare (no hook, no image).
    """
    cfg = preset(
        "case3", {"feature_source": source, "pace": "fast", "duration_s": (cycles + 1) * PERIOD_S}
    )
    marks: dict[int, tuple[float, float]] = {}

    def progress(k: int, n: int) -> None:
        if k == 1 or k == n:
            marks[k] = _clocks()

    if worker:
        n_cycles = cfg.n_cycles

        def put(message: tuple[object, ...]) -> None:  # the worker's messages to the parent
            if message[0] == "started":  # after the first cycle
                marks[1] = _clocks()
            elif message[0] == "progress" and message[2] == n_cycles:
                marks[n_cycles] = _clocks()

        slots = SlotPair.create(multiprocessing.get_context(), DEFAULT_SLOT_CAPACITY)
        job = RunJob(1, "bench", cfg, image_every=2, flush_every_s=0.5)
        run, publisher = prepare_job(job, put, slots, resources)
        result = run.execute()
        publisher.flush()
    else:
        result = ServoRun(cfg, image_every=0, progress=progress, resources=resources).execute()
    n = int(result.rows.shape[0])
    out: dict[str, object] = {"status": str(result.status), "cycles": n - 1}
    out.update(_rates(n - 1, marks[1], marks[n]))
    out["cycle_wall_ms_p50"] = result.summary.cycle_wall_ms_p50
    return out


def _problem(shape: str) -> tuple[str, dict[str, object], np.ndarray, np.ndarray]:
    """The 1×2 (CASE 3) or 6×7 (arm7_pose) problem: preset, overrides, the true Jacobian
    (m, n) [px/deg] of a linear stand-in plant and the start angles (n,) [deg]."""
    rng = np.random.default_rng(1)
    if shape == "1x2":
        return "case3", {}, np.array([[-5.9, -1.3]]), np.array([0.0, 50.0])
    J = rng.normal(0.0, 3.0, size=(6, 7)) + 4.0 * np.eye(6, 7)
    J0 = J + rng.normal(0.0, 0.3, size=J.shape)
    overrides = {"J0": J0.tolist(), "J0_init": {"kind": "given"}}
    return "arm7_pose", overrides, J, np.array([0.0, 40.0, 0.0, 90.0, 0.0, 50.0, 0.0])


def controller_step_us(method: str, shape: str, steps: int) -> float:
    """Median time of one ``Method.step`` [µs] over ``steps`` steps of a closed loop.

    The method drives a linear stand-in plant (x = x0 + J (θ − θ0), τ from θ) after a
    target moving on a circle, so the estimate keeps learning and Φ2 sees the ranges as
    in a run; only the step itself is timed.
    """
    base, overrides, J, theta0 = _problem(shape)
    cfg = preset(base, {"method": method, **overrides})
    ctl: Method = make_method(method, method_settings(cfg))
    m = J.shape[0]
    x0 = np.full(m, 160.0)
    theta = theta0.copy()
    times = np.empty(steps)
    clock = time.perf_counter
    for k in range(steps):
        t = k * PERIOD_S
        angle = 0.5 * t + np.arange(m)
        xd = x0 + 15.0 * np.sin(angle)
        xd_next = x0 + 15.0 * np.sin(angle + 0.5 * PERIOD_S)
        obs = Observation(
            features_px=x0 + J @ (theta - theta0),
            target_px=xd,
            theta_deg=theta.copy(),
            tau_Nm=10.0 * np.cos(np.radians(theta)),
            period_s=PERIOD_S,
            next_target_px=xd_next,
        )
        t0 = clock()
        rec = ctl.step(obs, true_jacobian=J) if ctl.oracle else ctl.step(obs)
        times[k] = clock() - t0
        theta = theta + rec.u_deg
    return float(np.median(times)) * 1e6


def main() -> None:
    """Measure every figure and print it."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--cycles", type=int, default=1500, help="control cycles per figure")
    parser.add_argument("--repeats", type=int, default=3, help="measurements per figure")
    parser.add_argument("--steps", type=int, default=2000, help="controller steps per figure")
    args = parser.parse_args()
    emit(
        figure="machine",
        python=platform.python_version(),
        numpy=np.__version__,
        mujoco=mujoco.__version__,
        cpus=os.cpu_count(),
        mujoco_gl=os.environ.get("MUJOCO_GL"),
        load_average=load_average(),
    )
    bounds: dict[str, dict[str, float]] = {}
    for name, render, track in (
        ("physics", False, False),
        ("physics+render", True, False),
        ("physics+render+track", True, True),
    ):
        rates = [bound_rates(args.cycles, render=render, track=track) for _ in range(args.repeats)]
        best = {key: max(r[key] for r in rates) for key in ("cycles_per_s", "cycles_per_cpu_s")}
        bounds[name] = best
        emit(
            figure="bound",
            name=name,
            steps_per_cycle=34,
            **{key: round(value, 1) for key, value in best.items()},
        )
    resources = SimResources()
    resources.warm_up(CAMERA)
    for source, bound, worker in (
        ("projection", "physics", False),
        ("vision", "physics+render+track", False),
        ("projection", "physics", True),
        ("vision", "physics+render+track", True),
    ):
        runs = [
            run_rates(source, args.cycles, resources, worker=worker) for _ in range(args.repeats)
        ]
        best_run = {
            key: max(float(r[key]) for r in runs)  # type: ignore[arg-type]
            for key in ("cycles_per_s", "cycles_per_cpu_s")
        }
        emit(
            figure="run",
            preset="case3",
            feature_source=source,
            pace="fast",
            wiring="worker" if worker else "bare",
            status=[r["status"] for r in runs],
            cycles=runs[0]["cycles"],
            cycle_wall_ms_p50=min(float(r["cycle_wall_ms_p50"] or 0.0) for r in runs),  # type: ignore[arg-type]
            **{key: round(value, 1) for key, value in best_run.items()},
            bound=bound,
            ratio_to_bound=round(best_run["cycles_per_s"] / bounds[bound]["cycles_per_s"], 3),
            ratio_to_bound_cpu=round(
                best_run["cycles_per_cpu_s"] / bounds[bound]["cycles_per_cpu_s"], 3
            ),
        )
    resources.close()
    for shape in ("1x2", "6x7"):
        for method in (
            "adaptive_wpinv",
            "adaptive_pinv",
            "adaptive_gradient_projection",
            "adaptive_wln",
            "calibrated_ibvs",
        ):
            us = min(controller_step_us(method, shape, args.steps) for _ in range(args.repeats))
            emit(figure="controller", method=method, shape=shape, step_us_p50=round(us, 1))
    emit(figure="load_average", load_average=load_average())


if __name__ == "__main__":
    main()
