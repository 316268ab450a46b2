"""Start-up of ``pa10-servo run``: from the command to the first control cycle (JSON lines).

Two measurements, each in fresh interpreters (a benchmark, not a test):

- ``cli``: the real command line, ``pa10-servo run --quiet`` (CASE 3, vision unless
  ``--source``), launched ``--repeat`` times. A probe wraps the run's first progress
  callback to print the wall clock; start-up = that time minus the launch time (the
  Python interpreter's own start included). Printed: each time, min and median.
- ``phases``: the same steps one by one in a fresh interpreter, each timed: the
  interpreter, ``import server`` (GL back-end choice), the CLI's imports (pydantic,
  the config), building the config, the run stack (numpy, MuJoCo, OpenCV, core),
  the model compile (``Plant``), the feature source (renderer, first image, template)
  and the first cycle.
- ``server``: on a running ``pa10-servo serve`` (no view), the time from POST /api/runs
  to the run's first cycle (the first GET /api/runs/{id} whose ``live.k`` is set; polled
  every 5 ms), ``--repeat`` runs one after another: the warm worker's start.

Usage: ``python bench/startup.py [--repeat 5] [--source vision|projection]``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

PROBE = r"""
import sys, time
sys.argv = ["pa10-servo", "run", "--quiet", "--set", "duration_s=0.34", *EXTRA]
import server.sim.run as _run

_init = _run.ServoRun.__init__

def _wrapped(self, *args, **kwargs):
    inner = kwargs.get("progress")
    def progress(k, n):
        if k == 1:
            print("FIRST_CYCLE", repr(time.time()), file=sys.stderr, flush=True)
        if inner is not None:
            inner(k, n)
    kwargs["progress"] = progress
    _init(self, *args, **kwargs)

_run.ServoRun.__init__ = _wrapped
from server.cli import console
console()
"""

PHASES = r"""
import time, json
marks = [("interpreter", time.time())]
def mark(name):
    marks.append((name, time.time()))
import server
mark("import server (GL back-end)")
import pydantic, tqdm
from server.sim.config import preset
mark("CLI imports (pydantic, config)")
config = preset("case3", {"duration_s": 0.34, "feature_source": SOURCE})
mark("build the config")
import numpy, mujoco, cv2, core
from server.sim import run
mark("run stack imports (numpy, MuJoCo, OpenCV, core)")
from server.sim.plant import Plant
plant = Plant(timestep_s=config.physics_timestep_s, active_joints=config.active_joints)
mark("model compile (Plant)")
source = run.make_feature_source(config)
source.reset(plant.model, plant.data)
mark("feature source (renderer, first image, template)")
source.close()
first = []
run.ServoRun(config, progress=lambda k, n: first.append(time.time()) if k == 1 else None).execute()
marks.append(("ServoRun set-up again + first cycle", first[0]))
print(json.dumps(marks))
"""


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


def cli_once(source: str) -> float:
    """Seconds from launching the CLI to the end of its first control cycle."""
    extra = ["--set", f'feature_source="{source}"']
    code = PROBE.replace("EXTRA", repr(extra))
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=_env(), cwd=ROOT
    )
    for line in proc.stderr.splitlines():
        if line.startswith("FIRST_CYCLE"):
            return float(line.split()[1]) - t0
    raise RuntimeError(f"no first cycle (exit {proc.returncode}): {proc.stderr[-2000:]}")


def phases_once(source: str) -> dict[str, float]:
    """Seconds spent in each start-up step, in a fresh interpreter."""
    t0 = time.time()
    proc = subprocess.run(
        [sys.executable, "-c", PHASES.replace("SOURCE", repr(source))],
        capture_output=True,
        text=True,
        env=_env(),
        cwd=ROOT,
        check=True,
    )
    marks = json.loads(proc.stdout.strip().splitlines()[-1])
    out: dict[str, float] = {}
    prev = t0
    for name, stamp in marks:
        out[name] = round(stamp - prev, 4)
        prev = stamp
    out["total"] = round(prev - t0, 4)
    return out


def server_starts(source: str, repeat: int) -> list[float]:
    """Seconds from POST /api/runs to the first cycle, ``repeat`` runs one after another."""
    import httpx
    from live_timing import ServerProcess, temp_data_dir

    times = []
    with (
        temp_data_dir("pa10-bench-start-") as data,
        ServerProcess(data, view=False) as srv,
        httpx.Client(base_url=srv.url, timeout=30.0) as client,
    ):
        body = {"preset": "case3", "overrides": {"feature_source": source, "duration_s": 0.34}}
        for _ in range(repeat):
            t0 = time.perf_counter()
            run_id = client.post("/api/runs", json=body).json()["id"]
            while True:
                run = client.get(f"/api/runs/{run_id}").json()
                if (run.get("live") or {}).get("k") is not None or run["n_samples"] > 0:
                    times.append(time.perf_counter() - t0)
                    break
                time.sleep(0.005)
            while client.get(f"/api/runs/{run_id}").json()["status"] in ("queued", "running"):
                time.sleep(0.05)
    return times


def main() -> None:
    """Parse the options, measure, print one JSON line per figure."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeat", type=int, default=5, help="launches of each measurement")
    parser.add_argument("--source", default="vision", choices=["vision", "projection"])
    args = parser.parse_args()
    times = [cli_once(args.source) for _ in range(args.repeat)]
    print(
        json.dumps(
            {
                "figure": "cli_to_first_cycle_s",
                "feature_source": args.source,
                "runs_s": [round(t, 3) for t in times],
                "min_s": round(min(times), 3),
                "median_s": round(statistics.median(times), 3),
            }
        )
    )
    runs = [phases_once(args.source) for _ in range(args.repeat)]
    median = {k: round(statistics.median(r[k] for r in runs), 3) for k in runs[0]}
    print(json.dumps({"figure": "startup_phases_s", "feature_source": args.source, **median}))
    starts = server_starts(args.source, args.repeat)
    print(
        json.dumps(
            {
                "figure": "server_post_to_first_cycle_s",
                "feature_source": args.source,
                "runs_s": [round(t, 3) for t in starts],
                "median_s": round(statistics.median(starts), 3),
            }
        )
    )


if __name__ == "__main__":
    main()
