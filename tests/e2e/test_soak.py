"""Soak: many short runs through the API and the run manager; memory and descriptors stay flat.

A child process (this file run as a script) serves the app in process through
``TestClient`` (lifespan, run manager, SQLite store, REST routes) and loops
over batches of runs: two 7-joint ``projection`` runs (108 columns a row), a
``vision`` run (rendered images, a renderer per run) with a live gain change,
every other batch a long run stopped once it runs, then a page of samples, a
CSV and a JSON export, and the deletion of every run. After each batch it
reports its RSS (``/proc/self/status``), the bytes glibc's malloc has handed
out (``mallinfo2``: numpy rows and images live there), Python's allocated
blocks and its open file descriptors. The test checks the growth after a
warm-up against limits that a real leak exceeds: keeping every run's rows
(~0.3 MB a run) or images (~5 MB a run) in memory, or its objects, or a
descriptor. A second test injects such a leak and checks that it is caught.

The child runs with ``MALLOC_ARENA_MAX=2``: glibc otherwise opens up to 8
arenas per core for the short-lived run threads, and RSS then climbs for
minutes before it levels off — allocator warm-up, not a leak.

Length is counted in batches, never in seconds, so that a slow or busy machine soaks
as many runs as a fast one: ``PA10_SERVO_SOAK_BATCHES`` batches after a warm-up of
4 batches (10 % of a long soak, at most 20): default 8; e.g.
``PA10_SERVO_SOAK_BATCHES=300`` for a long soak.
"""

from __future__ import annotations

import argparse
import ctypes
import gc
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[2]
SOAK_BATCHES = int(os.environ.get("PA10_SERVO_SOAK_BATCHES", "8"))
MB = 2**20

pytestmark = pytest.mark.slow

J7 = {
    "feature_source": "projection",
    "pace": "fast",
    "duration_s": 20.0,
    "active_joints": [1, 2, 3, 4, 5, 6, 7],
    "features": ["u", "v"],
    "J0": [[0.0, -10.0, 0.0, -5.0, 0.0, -1.0, 0.0], [5.0, 0.0, 3.0, 0.0, 1.0, 0.0, 1.0]],
    "target": {"schedule": {"kind": "steps", "steps": [{"t_s": 0.5, "offset_px": [-20.0, 10.0]}]}},
}
VISION = {"feature_source": "vision", "pace": "fast", "duration_s": 2.0}
LONG = {"feature_source": "projection", "pace": "fast", "duration_s": 600.0}
ENDED = {"finished", "stopped", "failed", "interrupted"}


# --- limits ---------------------------------------------------------------------------
def violations(samples: list[dict[str, Any]], warmup: int) -> list[str]:
    """What grew too much after ``warmup`` batches, from the child's per-batch samples.

    Growth is the median of the last three samples minus the median of the first
    three after the warm-up (last minus first with fewer than eight samples);
    each limit is a fixed allowance plus a small one per run, so that a long soak
    is held to the same rate as a short one. ``rss_mb`` is measured after
    ``malloc_trim`` (free heap pages given back), ``rss_raw_mb`` before it.
    """
    after = [s for s in samples if s["batch"] >= warmup]
    if len(after) < 4:
        return [f"only {len(after)} samples after the warm-up: too short to judge"]
    runs = after[-1]["runs"] - after[0]["runs"]
    k = 3 if len(after) >= 8 else 1

    def growth(key: str) -> float:
        first = sorted(s[key] for s in after[:k])[k // 2]
        last = sorted(s[key] for s in after[-k:])[k // 2]
        return float(last - first)

    limits = {
        "rss_mb": 4.0 + 0.008 * runs,  # keeping a run's rows: ~0.3 MB, its images: ~5 MB
        "rss_raw_mb": 48.0 + 0.05 * runs,  # free memory malloc keeps comes and goes
        "heap_mb": 1.0 + 0.004 * runs,
        "py_blocks": 3000 + 30 * runs,
        "fds": 2,
    }
    out = []
    for key, limit in limits.items():
        g = growth(key)
        if g > limit:
            out.append(
                f"{key} grew by {g:.3g} over {runs} runs after the warm-up (limit {limit:.3g})"
            )
    return out


def run_child(batches: int, leak: str = "") -> list[dict[str, Any]]:
    """Run the soak child for ``batches`` batches; its per-batch samples (one per batch).

    The timeout is a safety net against a hang only (minutes a batch; a batch takes
    seconds even on a busy machine): the length itself is the number of batches.
    """
    env = os.environ | {"MALLOC_ARENA_MAX": "2"}
    env.pop("PA10_SERVO_TOKEN", None)
    argv = [sys.executable, str(Path(__file__)), "--batches", str(batches), "--leak", leak]
    done = subprocess.run(
        argv,
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=600 + 120 * batches,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-4000:]
    samples = [json.loads(line) for line in done.stdout.splitlines() if line.startswith("{")]
    assert len(samples) == batches, (len(samples), samples[-1:])
    assert all(not s["errors"] for s in samples), samples[-1:]
    return samples


def _warmup(batches: int) -> int:
    """Warm-up batches before a soak of ``batches``: 10 %, between 4 and 20."""
    return min(max(4, batches // 10), 20)


def test_memory_and_descriptors_stay_flat_over_many_runs() -> None:
    warmup = _warmup(SOAK_BATCHES)
    samples = run_child(warmup + SOAK_BATCHES)
    last = samples[-1]
    first = samples[warmup]
    print(
        f"\nsoak: {last['runs']} runs in {last['t_s']:.0f} s; from the end of the warm-up: "
        + ", ".join(
            f"{key} {first[key]:.6g} -> {last[key]:.6g}"
            for key in ("rss_mb", "rss_raw_mb", "heap_mb", "py_blocks", "fds")
        )
    )
    assert last["runs"] >= 3 * len(samples)
    problems = violations(samples, warmup)
    assert not problems, (problems, samples)


def test_the_soak_catches_a_run_keeping_its_rows_in_memory() -> None:
    samples = run_child(1 + 10, leak="rows")
    problems = violations(samples, 1)
    flagged = {p.split()[0] for p in problems}
    assert {"rss_mb", "heap_mb"} <= flagged, (problems, samples)


# --- the child --------------------------------------------------------------------------
class _MallInfo2(ctypes.Structure):
    _fields_ = [
        (name, ctypes.c_size_t)
        for name in (
            "arena",
            "ordblks",
            "smblks",
            "hblks",
            "hblkhd",
            "usmblks",
            "fsmblks",
            "uordblks",
            "fordblks",
            "keepcost",
        )
    ]


def _malloc_bytes() -> tuple[int, int]:
    """Bytes malloc has handed out and not got back, and bytes it holds from the system."""
    libc = ctypes.CDLL(None)
    libc.mallinfo2.restype = _MallInfo2
    info = libc.mallinfo2()
    return int(info.uordblks + info.hblkhd), int(info.arena + info.hblkhd)


def _rss_bytes() -> int:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) * 1024
    raise RuntimeError("no VmRSS")


def _inject_leak(kind: str) -> list[Any]:
    """Make the manager keep every batch of rows it stores (the leak the soak must catch)."""
    kept: list[Any] = []
    if kind == "rows":
        from server.manager import RunManager

        original = RunManager._on_samples

        def keep(self: RunManager, entry: Any, first_k: int, rows: Any) -> None:
            kept.append(rows.copy())
            original(self, entry, first_k, rows)

        RunManager._on_samples = keep  # type: ignore[method-assign]
    return kept


def _batch(client: Any, i: int, errors: list[str]) -> int:
    """One batch of runs through the API; the number of runs it made."""

    def post(overrides: dict[str, Any]) -> str | None:
        r = client.post("/api/runs", json={"preset": "case3", "overrides": overrides})
        if r.status_code != 201:
            errors.append(f"POST {r.status_code} {r.text[:200]}")
            return None
        return str(r.json()["id"])

    ids = [post(J7), post(J7), post(VISION)]
    if i % 2:
        ids.append(post(LONG))
    run_ids = [x for x in ids if x is not None]
    live = client.patch(f"/api/runs/{run_ids[2]}/params", json={"gain": 0.06})
    if live.status_code not in (200, 409):  # 409: it has already ended
        errors.append(f"PATCH {live.status_code}")
    if i % 2:
        long_id = run_ids[3]
        # it starts once a J7 run ends: a safety bound only a hang reaches, as for the ends
        deadline = time.monotonic() + 120.0
        while client.get(f"/api/runs/{long_id}").json()["status"] == "queued":
            if time.monotonic() > deadline:
                errors.append("the long run never started")
                break
            time.sleep(0.02)
        client.post(f"/api/runs/{long_id}/stop")
    for run_id in run_ids:
        deadline = time.monotonic() + 120.0
        while client.get(f"/api/runs/{run_id}").json()["status"] not in ENDED:
            if time.monotonic() > deadline:
                errors.append(f"run {run_id} did not end")
                break
            time.sleep(0.02)
    for run_id in run_ids:
        status = client.get(f"/api/runs/{run_id}").json()["status"]
        if status not in ("finished", "stopped"):
            errors.append(f"run {run_id} ended {status}")
    client.get(f"/api/runs/{run_ids[0]}/samples", params={"limit": 1000})
    if len(client.get(f"/api/runs/{run_ids[0]}/export").content) < 1000:
        errors.append("empty CSV")
    client.get(f"/api/runs/{run_ids[2]}/export", params={"format": "json"})
    for run_id in run_ids:
        if client.delete(f"/api/runs/{run_id}").status_code != 204:
            errors.append(f"DELETE {run_id}")
    return len(run_ids)


def child_main(argv: list[str]) -> int:
    """The soak loop; prints one JSON line per batch."""
    parser = argparse.ArgumentParser()
    parser.add_argument("--batches", type=int, required=True)
    parser.add_argument("--leak", default="")
    args = parser.parse_args(argv)
    from fastapi.testclient import TestClient

    import server  # noqa: F401  (MUJOCO_GL before mujoco loads)
    from server.app import create_app
    from server.settings import Settings

    kept = _inject_leak(args.leak)
    with tempfile.TemporaryDirectory(prefix="pa10-soak-") as tmp:
        settings = Settings(
            data_dir=Path(tmp) / "data", web_dir=None, flush_every_s=0.1, max_parallel=2
        )
        t0 = time.monotonic()
        runs = 0
        with TestClient(create_app(settings)) as client:
            for i in range(args.batches):
                errors: list[str] = []
                runs += _batch(client, i, errors)
                gc.collect()
                rss_raw = _rss_bytes()
                ctypes.CDLL(None).malloc_trim(0)  # give free heap pages back: RSS = what is kept
                heap, held = _malloc_bytes()
                sample = {
                    "batch": i,
                    "t_s": time.monotonic() - t0,
                    "runs": runs,
                    "rss_raw_mb": rss_raw / MB,
                    "rss_mb": _rss_bytes() / MB,
                    "heap_mb": heap / MB,
                    "malloc_held_mb": held / MB,
                    "py_blocks": sys.getallocatedblocks(),
                    "fds": len(os.listdir("/proc/self/fd")),
                    "kept": len(kept),
                    "errors": errors,
                }
                print(json.dumps(sample), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(child_main(sys.argv[1:]))
