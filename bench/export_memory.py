"""Peak memory of the server while it exports the largest allowed run (JSON lines).

Fills a fresh data directory with one finished run of ``--rows`` samples (default
200,000: the server's ``max_samples``) in the widest sample layout of the presets
(``arm7_pose``), starts a real ``pa10-servo serve`` on it (no view) and downloads the
run as CSV, JSON and NPZ, one after another. For each: the server's resident set
before the download and its peak during it (``VmHWM`` of ``/proc/<pid>/status``, reset
through ``/proc/<pid>/clear_refs`` before each download), the size and the time.

``--compare`` also builds the JSON and NPZ documents in memory, as the server did before
it streamed them (``to_json_bytes``/``to_npz_bytes`` on all rows), in a fresh interpreter,
and reports that interpreter's peak RSS over its RSS with the rows loaded.

Usage: ``python bench/export_memory.py [--rows 200000] [--compare]``.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import httpx
import numpy as np
from live_timing import ROOT, ServerProcess, emit, machine, temp_data_dir

from server.settings import DB_FILE
from server.sim.columns import sample_columns
from server.sim.config import preset
from server.sim.types import RunStatus
from server.store import RunStore

PRESET = "arm7_pose"


def status_kb(pid: int, key: str) -> int:
    """A ``/proc/<pid>/status`` figure in kB (``VmRSS``, ``VmHWM``)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith(key + ":"):
            return int(line.split()[1])
    raise RuntimeError(f"no {key} for pid {pid}")


def seed(data: Path, n_rows: int) -> tuple[str, int]:
    """One finished run of ``n_rows`` synthetic rows; its id and column count."""
    config = preset(PRESET, {"duration_s": 3600.0})
    columns = sample_columns(config)
    data.mkdir(parents=True, exist_ok=True)
    rng = np.random.default_rng(0)
    with RunStore(data / DB_FILE) as store:
        run_id = store.create_run(config.model_dump(mode="json"), PRESET)
        store.set_columns(run_id, columns)
        store.mark_running(run_id)
        for k0 in range(0, n_rows, 5000):
            n = min(5000, n_rows - k0)
            rows = rng.normal(size=(n, len(columns)))
            rows[:, 0] = np.arange(k0, k0 + n)
            store.append_samples(run_id, k0, rows)
        store.finish_run(run_id, RunStatus.FINISHED, None, None)
    return run_id, len(columns)


def download(srv: ServerProcess, run_id: str, fmt: str) -> dict[str, Any]:
    """Stream one export to nowhere; the server's memory around it."""
    Path(f"/proc/{srv.pid}/clear_refs").write_text("5")  # reset VmHWM to VmRSS
    before = status_kb(srv.pid, "VmRSS")
    size = 0
    t0 = time.perf_counter()
    with (
        httpx.Client(base_url=srv.url, timeout=600.0) as client,
        client.stream("GET", f"/api/runs/{run_id}/export", params={"format": fmt}) as resp,
    ):
        resp.raise_for_status()
        for chunk in resp.iter_raw():
            size += len(chunk)
    elapsed = time.perf_counter() - t0
    peak = status_kb(srv.pid, "VmHWM")
    return {
        "figure": "export_memory",
        "format": fmt,
        "bytes": size,
        "seconds": elapsed,
        "server_rss_before_mb": before / 1024,
        "server_peak_rss_mb": peak / 1024,
        "server_peak_over_before_mb": (peak - before) / 1024,
    }


BUILD = r"""
import json, resource, sys
from pathlib import Path
from server.export import to_json_bytes, to_npz_bytes
from server.store import RunStore
def rss_kb():
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
with RunStore(Path(sys.argv[1])) as store:
    _, rows = store.samples(sys.argv[2])
    cols = list(store.get_run(sys.argv[2]).columns)
base = rss_kb()
Path("/proc/self/clear_refs").write_text("5")
data = (to_json_bytes if sys.argv[3] == "json" else to_npz_bytes)({"id": sys.argv[2]}, cols, rows)
peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
hwm = [int(l.split()[1]) for l in Path("/proc/self/status").read_text().splitlines()
       if l.startswith("VmHWM:")][0]
print(json.dumps({"bytes": len(data), "rows_loaded_rss_mb": base / 1024,
                  "peak_over_rows_loaded_mb": (hwm - base) / 1024}))
"""


def built_in_memory(db: Path, run_id: str, fmt: str) -> dict[str, Any]:
    """The old way: the whole document built in memory, in a fresh interpreter."""
    out = subprocess.run(
        [sys.executable, "-c", BUILD, str(db), run_id, fmt],
        capture_output=True,
        text=True,
        check=True,
        cwd=ROOT,
    )
    import json

    return {"figure": "export_memory_built", "format": fmt, **json.loads(out.stdout)}


def main() -> None:
    """Parse the options, seed, measure, print."""
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--rows", type=int, default=200_000, help="samples of the run")
    parser.add_argument("--compare", action="store_true", help="also build in memory")
    args = parser.parse_args()
    emit(**machine())
    with temp_data_dir("pa10-bench-export-") as data:
        run_id, width = seed(data, args.rows)
        emit(figure="export_run", rows=args.rows, columns=width, preset=PRESET)
        with ServerProcess(data, view=False) as srv:
            for fmt in ("csv", "json", "npz"):
                emit(**download(srv, run_id, fmt))
        if args.compare:
            for fmt in ("json", "npz"):
                emit(**built_in_memory(data / DB_FILE, run_id, fmt))


if __name__ == "__main__":
    main()
