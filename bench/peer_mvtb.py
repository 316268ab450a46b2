"""pa10-servo's projection mode against the IBVS loop of the Machine Vision Toolbox for Python.

The peer is Peter Corke's Machine Vision Toolbox for Python (PyPI
``machinevision-toolbox-python``): its ``IBVS`` class servoes a ``CentralCamera`` on a
4-point target, kinematically (the camera's pose is integrated from the velocity command;
no arm, no physics, no rendering). Per step it projects the points, builds the point
image Jacobian with the true depths, takes ``-λ J⁺ e`` and moves the camera by
``SE3.Delta``, keeping a history entry. Ours is pa10-servo's CASE 3 in ``projection``
mode at fast pace, as ``bench/perf.py``'s ``run`` times it (its code, imported): 34
``mj_step`` of the PA10, the feature projection, the image Jacobian, the adaptive
controller, the rows and the snapshot per cycle. They do different amounts of work per
step; the ratio says what a cycle of each costs on this machine, not which is "better".

One invocation, one machine: the script makes the peer's own virtual environment outside
the repository (``--venv``, by default in the user's cache folder; reused when it already
imports the toolbox), installs the toolbox there from PyPI with pip, and times it in a
subprocess of that environment (graphics off, its ``step`` called ``--steps`` times after
one warm-up step; the termination tolerance is 0 so that every step does the full work;
its plotting and animation are not involved). Peer and ours alternate (peer, ours, peer,
ours, ... ``--pairs`` times) so that both meet the same load. JSON lines: ``machine``,
one ``peer`` and one ``ours`` line per pass (wall and CPU rates), ``summary`` (the best
rate of each, their ratios, the versions) and ``load_average`` first and last.

Exit code 1 with a message on standard error when the peer cannot be installed or run.

Usage: ``python bench/peer_mvtb.py [--steps 2000] [--cycles 1000] [--pairs 2]
[--venv DIR] [--peer-spec machinevision-toolbox-python]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import venv
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import perf  # bench/perf.py: its run, clocks and JSON lines (it imports server first)

PEER_PACKAGE = "machinevision-toolbox-python"

PEER_CODE = r"""
import json, sys, time
from importlib.metadata import version
import numpy as np
from spatialmath import SE3
from machinevisiontoolbox import IBVS, CentralCamera, mkgrid

steps = int(sys.argv[1])
# The toolbox's own IBVS example (its docstring): the camera at (1, 1, -3) turned by 0.6
# rad about z, a square of 4 points 0.5 m wide 3 m in front, the desired image a square of
# 400 px around the principal point; the true depths; the default gain 0.08.
camera = CentralCamera.Default(pose=SE3.Trans(1, 1, -3) * SE3.Rz(0.6))
P = mkgrid(2, side=0.5, pose=SE3.Tz(3))
p_d = 200 * np.array([[-1, -1, 1, 1], [-1, 1, 1, -1]]) + np.c_[camera.pp]
ibvs = IBVS(camera, P=P, p_d=p_d, graphics=False, eterm=0.0, lmbda=0.08)
ibvs.init()
ibvs.step(0)  # warm-up: not timed
w0, c0 = time.perf_counter(), time.process_time()
for k in range(1, steps + 1):
    if ibvs.step(k) < 0:
        raise SystemExit("IBVS step failed")
w1, c1 = time.perf_counter(), time.process_time()
print(json.dumps({
    "steps": steps,
    "steps_per_s": steps / (w1 - w0),
    "steps_per_cpu_s": steps / (c1 - c0) if c1 > c0 else 0.0,
    "error_px_first": float(ibvs.history[0].enorm),
    "error_px_last": float(ibvs.history[-1].enorm),
    "versions": {
        "python": sys.version.split()[0],
        "machinevision-toolbox-python": version("machinevision-toolbox-python"),
        "spatialmath-python": version("spatialmath-python"),
        "numpy": np.__version__,
    },
}))
"""


def default_venv() -> Path:
    """The peer's environment: in the user's cache folder, outside the repository."""
    cache = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(cache) / "pa10-servo-bench" / "mvtb-venv"


def _python(env_dir: Path) -> Path:
    return env_dir / ("Scripts" if os.name == "nt" else "bin") / "python"


def _imports(python: Path) -> bool:
    probe = [str(python), "-c", "import machinevisiontoolbox, spatialmath"]
    try:
        return subprocess.run(probe, capture_output=True, timeout=300).returncode == 0
    except (OSError, subprocess.TimeoutExpired):
        return False


def ensure_peer(env_dir: Path, spec: str) -> Path:
    """The peer's python, creating the environment and installing the toolbox if needed.

    Raises RuntimeError with pip's last lines when the install fails."""
    python = _python(env_dir)
    if python.exists() and _imports(python):
        return python
    print(f"installing {spec} into {env_dir} ...", file=sys.stderr, flush=True)
    venv.EnvBuilder(with_pip=True, clear=True).create(env_dir)
    cmd = [str(python), "-m", "pip", "install", "--quiet", "--disable-pip-version-check", spec]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not _imports(python):
        tail = "\n".join((proc.stderr or proc.stdout).strip().splitlines()[-5:])
        raise RuntimeError(f"pip install {spec} failed (exit {proc.returncode}):\n{tail}")
    return python


def peer_rates(python: Path, steps: int) -> dict[str, object]:
    """One timed IBVS run of ``steps`` steps in a subprocess of the peer's environment."""
    env = {**os.environ, "MPLBACKEND": "Agg", "PYTHONPATH": ""}
    proc = subprocess.run(
        [str(python), "-c", PEER_CODE, str(steps)],
        capture_output=True,
        text=True,
        env=env,
        cwd=str(python.parent),  # not the repository: nothing of ours on its path
    )
    if proc.returncode != 0:
        tail = "\n".join(proc.stderr.strip().splitlines()[-5:])
        raise RuntimeError(f"the peer's IBVS run failed (exit {proc.returncode}):\n{tail}")
    out: dict[str, object] = json.loads(proc.stdout.strip().splitlines()[-1])
    return out


def main() -> None:
    """Install the peer if needed, alternate peer and ours, print the figures."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--steps", type=int, default=2000, help="IBVS steps of the peer a pass")
    parser.add_argument("--cycles", type=int, default=1000, help="CASE 3 cycles of ours a pass")
    parser.add_argument("--pairs", type=int, default=2, help="(peer, ours) passes")
    parser.add_argument("--venv", type=Path, default=None, help="the peer's environment")
    parser.add_argument("--peer-spec", default=PEER_PACKAGE, help="pip requirement of the peer")
    args = parser.parse_args()
    env_dir = (args.venv or default_venv()).expanduser().resolve()
    repo = Path(__file__).resolve().parent.parent
    if env_dir.is_relative_to(repo):
        parser.error("--venv must be outside the repository")
    try:
        python = ensure_peer(env_dir, args.peer_spec)
    except (RuntimeError, OSError) as exc:
        print(f"peer_mvtb: the peer cannot be installed: {exc}", file=sys.stderr)
        sys.exit(1)

    perf.emit(
        figure="machine",
        python=platform.python_version(),
        numpy=perf.np.__version__,
        mujoco=perf.mujoco.__version__,
        cpus=os.cpu_count(),
        load_average=perf.load_average(),
    )
    resources = perf.SimResources()
    resources.warm_up(perf.CAMERA)
    peers: list[dict[str, object]] = []
    ours: list[dict[str, object]] = []
    try:
        for k in range(args.pairs):
            try:
                p = peer_rates(python, args.steps)
            except (RuntimeError, ValueError, OSError) as exc:
                print(f"peer_mvtb: {exc}", file=sys.stderr)
                sys.exit(1)
            peers.append(p)
            perf.emit(
                figure="peer",
                **{"pass": k + 1},
                steps=p["steps"],
                steps_per_s=round(float(p["steps_per_s"]), 1),  # type: ignore[arg-type]
                steps_per_cpu_s=round(float(p["steps_per_cpu_s"]), 1),  # type: ignore[arg-type]
                error_px_first=round(float(p["error_px_first"]), 2),  # type: ignore[arg-type]
                error_px_last=float(p["error_px_last"]),  # type: ignore[arg-type]
                load_average=perf.load_average(),
            )
            o = perf.run_rates("projection", args.cycles, resources)
            ours.append(o)
            perf.emit(
                figure="ours",
                **{"pass": k + 1},
                preset="case3",
                feature_source="projection",
                pace="fast",
                status=o["status"],
                cycles=o["cycles"],
                cycles_per_s=round(float(o["cycles_per_s"]), 1),  # type: ignore[arg-type]
                cycles_per_cpu_s=round(float(o["cycles_per_cpu_s"]), 1),  # type: ignore[arg-type]
                load_average=perf.load_average(),
            )
    finally:
        resources.close()

    def best(rows: list[dict[str, object]], key: str) -> float:
        return max(float(r[key]) for r in rows)  # type: ignore[arg-type]

    peer_wall, peer_cpu = best(peers, "steps_per_s"), best(peers, "steps_per_cpu_s")
    ours_wall, ours_cpu = best(ours, "cycles_per_s"), best(ours, "cycles_per_cpu_s")
    perf.emit(
        figure="summary",
        pairs=args.pairs,
        peer_steps_per_s=round(peer_wall, 1),
        peer_steps_per_cpu_s=round(peer_cpu, 1),
        ours_cycles_per_s=round(ours_wall, 1),
        ours_cycles_per_cpu_s=round(ours_cpu, 1),
        ratio_ours_to_peer=round(ours_wall / peer_wall, 3),
        ratio_ours_to_peer_cpu=round(ours_cpu / peer_cpu, 3),
        peer_versions=peers[0]["versions"],
        ours_versions={
            "python": platform.python_version(),
            "numpy": perf.np.__version__,
            "mujoco": perf.mujoco.__version__,
        },
    )
    perf.emit(figure="load_average", load_average=perf.load_average())


if __name__ == "__main__":
    main()
