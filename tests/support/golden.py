"""Golden runs: short projection runs whose rows and summary are kept in ``tests/golden/``.

They pin every exported number of the control cycle (the paper's method and each
baseline, a 1×2 and a 6×7 problem, strict limits, feed-forward, the rls estimator,
noise, latency and dropped frames, live changes of every live field while a run runs) so
that a change meant to be a pure speed-up can be shown to change nothing.
``tests/unit/test_golden_runs.py`` re-runs them.

Refresh the files (only for a change that is *meant* to change the numbers)::

    python -m tests.support.golden
"""

from __future__ import annotations

import gzip
import io
import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from server.export import to_csv_bytes
from server.sim.config import RunConfig, preset
from server.sim.types import Command
from server.workers import RunHooks, build_run
from server.workers.execute import thread_resources

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"
"""Where the golden CSVs (gzip) and summaries (JSON) are kept."""

RTOL = 1e-12
ATOL = 1e-12
"""Agreement asked of every value: |a − b| ≤ ATOL + RTOL·|b|."""

WALL_CLOCK_FIELDS = frozenset(
    {"wall_time_s", "realtime_factor", "cycles_per_wall_s"}
    | {
        f"{name}_{stat}"
        for name in ("control_period_ms", "cycle_wall_ms")
        for stat in ("mean", "p50", "p95", "p99", "max")
    }
)
"""Summary fields measured on the wall clock: not compared (they differ run to run)."""

_CASE3 = {"feature_source": "projection", "pace": "fast"}

CASES: dict[str, tuple[str, dict[str, Any]]] = {
    # the paper's method on CASE 3: Φ2 at W1's limits, Φ3, 353 cycles (to t = 12 s)
    "case3": ("case3", {**_CASE3, "duration_s": 12.0}),
    # strict limits, feed-forward, rls estimator, noise, latency and dropped frames
    "case3_strict_ff_rls_faults": (
        "case3",
        {
            **_CASE3,
            "duration_s": 8.0,
            "strict_limits": True,
            "feedforward": True,
            "estimator": "rls",
            "forgetting": 0.99,
            "noise_px": 0.3,
            "latency_frames": 1,
            "seed": 3,
            "camera_faults": {"drop_probability": 0.05},
        },
    ),
    # the paper's CASE 1: Φ = Φ1 + εI (cond(Φ) ≈ 1e9 amplifies any change in Φ1)
    "case1": ("case1", {**_CASE3, "duration_s": 5.0}),
    "case1_pinv": ("case1", {**_CASE3, "duration_s": 5.0, "method": "adaptive_pinv"}),
    "case3_gradient_projection": (
        "case3",
        {**_CASE3, "duration_s": 5.0, "method": "adaptive_gradient_projection"},
    ),
    "case3_wln": ("case3", {**_CASE3, "duration_s": 5.0, "method": "adaptive_wln"}),
    "case3_ibvs": ("case3", {**_CASE3, "duration_s": 5.0, "method": "calibrated_ibvs"}),
    # 7 joints on three marker corners (6×7): Ĵ(0) explored, Φ2 on every joint, + Φ3
    "arm7_pose": ("arm7_pose", {**_CASE3, "duration_s": 6.5}),
    # live changes of every live field (LIVE_CHANGES), on 1 × 2 and, after its exploration,
    # on 6 × 7
    "case3_live": ("case3", {**_CASE3, "duration_s": 6.0}),
    "arm7_pose_live": ("arm7_pose", {**_CASE3, "duration_s": 5.0}),
}
"""name → (preset, overrides) of each golden run."""

LIVE_CHANGES: dict[str, dict[int, dict[str, Any]]] = {
    "case3_live": {
        30: {"gain": 0.2},
        60: {"alpha": [1.0, 1e-4, 0.5]},
        90: {"joint_ranges_deg": {"w1": [40.0, 45.0]}},
        110: {"strict_limits": True},
        120: {
            "target": {
                "reference": "initial",
                "schedule": {"kind": "constant", "offset_px": [15.0]},
            }
        },
    },
    "arm7_pose_live": {
        40: {"gain": 0.15},
        70: {"alpha": [0.0, 2.0, 0.5]},
        100: {"joint_ranges_deg": {"s1": [-20.0, 20.0], "w1": [-60.0, 60.0]}},
        120: {"strict_limits": True},
    },
}
"""name → {k: change}: a golden run's live changes, each sent once cycle k − 1 has run and
so applied at the start of cycle k (its ``set`` event at t = k·T). A run with live changes
keeps its events in its summary file too."""


def config(name: str) -> RunConfig:
    """The configuration of golden run ``name``."""
    base, overrides = CASES[name]
    return preset(base, overrides)


def run(name: str) -> tuple[list[str], np.ndarray, dict[str, Any]]:
    """Run golden case ``name`` now: its columns, rows and summary (wall-clock fields dropped)."""
    changes = LIVE_CHANGES.get(name, {})
    sent: list[Any] = []

    def progress(k: int, n_cycles: int) -> None:  # in the run's thread, after each cycle
        if k in changes:
            sent[0].submit(Command("set", changes[k]))

    live_run = build_run(config(name), RunHooks(on_progress=progress), resources=thread_resources())
    sent.append(live_run)
    result = live_run.execute()
    summary = result.summary.model_dump(mode="json")
    kept = {k: v for k, v in summary.items() if k not in WALL_CLOCK_FIELDS}
    kept["status"] = str(result.status)
    kept["reason"] = result.reason
    if changes:
        kept["events"] = [
            {"t_s": e.t_s, "kind": e.kind, "payload": json.loads(json.dumps(e.payload))}
            for e in result.events
        ]
    return list(result.columns), np.asarray(result.rows), kept


def _paths(name: str) -> tuple[Path, Path]:
    return GOLDEN_DIR / f"{name}.csv.gz", GOLDEN_DIR / f"{name}.summary.json"


def load(name: str) -> tuple[list[str], np.ndarray, dict[str, Any]]:
    """The stored columns, rows and summary of golden case ``name``."""
    csv_path, summary_path = _paths(name)
    text = gzip.decompress(csv_path.read_bytes()).decode()
    header, _, body = text.partition("\n")
    columns = header.split(",")
    rows = np.loadtxt(io.StringIO(body), delimiter=",", ndmin=2) if body else np.zeros((0, 0))
    return columns, rows.reshape(-1, len(columns)), json.loads(summary_path.read_text())


def write(name: str) -> None:
    """Run golden case ``name`` and store its CSV (gzip, fixed mtime) and summary."""
    columns, rows, summary = run(name)
    csv_path, summary_path = _paths(name)
    GOLDEN_DIR.mkdir(parents=True, exist_ok=True)
    csv_path.write_bytes(gzip.compress(to_csv_bytes(columns, rows), 9, mtime=0))
    summary_path.write_text(json.dumps(summary, indent=1, sort_keys=True) + "\n")


def differences(got: Any, want: Any, where: str = "") -> list[str]:
    """Where two JSON-like values differ beyond RTOL/ATOL (numbers) or at all (the rest)."""
    if isinstance(want, Mapping) and isinstance(got, Mapping):
        out = [f"{where}.{k}: missing" for k in want if k not in got]
        out += [f"{where}.{k}: unexpected" for k in got if k not in want]
        for k in want:
            if k in got:
                out += differences(got[k], want[k], f"{where}.{k}")
        return out
    if isinstance(want, list) and isinstance(got, list):
        if len(got) != len(want):
            return [f"{where}: length {len(got)} != {len(want)}"]
        return [
            d
            for i, (g, w) in enumerate(zip(got, want, strict=True))
            for d in differences(g, w, f"{where}[{i}]")
        ]
    numbers = (int, float)
    if (
        isinstance(want, numbers)
        and isinstance(got, numbers)
        and not isinstance(want, bool)
        and not isinstance(got, bool)
    ):
        if math.isclose(got, want, rel_tol=RTOL, abs_tol=ATOL) or got == want:
            return []
        return [f"{where}: {got!r} != {want!r}"]
    return [] if got == want else [f"{where}: {got!r} != {want!r}"]


def main() -> None:
    """Rewrite every golden file."""
    for name in CASES:
        write(name)
        print(name, *(p.stat().st_size for p in _paths(name)))


if __name__ == "__main__":
    main()
