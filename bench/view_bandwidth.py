"""What the live view's plots, Ĵ table and camera rays send per browser: prints JSON lines.

For each preset (CASE 3: 1 × 2; arm7_pose: 6 × 7) a realtime run goes through a real run
manager (in a worker process) with the live view on a free loopback port; no browser is
needed, since the view counts the plot data it hands viser (what each browser is sent;
viser adds its own framing and zstd compression), but one websocket client is connected
(`Watcher`): without a client the view draws and sends nothing. After the 30 s plot
window has filled, it reads over 5 s: the plot data rate [kB/s], the refresh rate it
keeps to within the budget [Hz], the points per series, one refresh's size, the size of
the Ĵ table's text and how often it changed, the rays drawn in the 3-D scene (one to each
tracked and each desired point) and the bytes of their arrays (per second and per pose
drawn), the view thread's CPU and the snapshot rate. ``unbounded_kB_s`` is what the same
plots would send with every held cycle at the 5 Hz default (no bounds).

Usage: ``python bench/view_bandwidth.py [--presets case3 arm7_pose] [--fill 31] [--window 5]``.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import platform
import shutil
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import msgspec
import viser
from live_timing import wait_for
from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

import server  # noqa: F401  (MUJOCO_GL as the server picks it)
from server.sim.config import preset


class Watcher:
    """A websocket client viser counts as a connected browser (it reads and drops all).

    viser counts a client once its first camera message arrives; the view draws only
    while at least one is connected.
    """

    def __init__(self, port: int) -> None:
        self.ws = connect(
            f"ws://127.0.0.1:{port}",
            origin=f"http://127.0.0.1:{port}",  # type: ignore[arg-type]
            subprotocols=[f"viser-v{viser.__version__}"],  # type: ignore[list-item]
            open_timeout=30,
        )
        self._reader = threading.Thread(target=self._drain, daemon=True)
        self._reader.start()
        camera = {
            "wxyz": [1.0, 0.0, 0.0, 0.0],
            "position": [0.0, -2.0, 1.0],
            "fov": 1.0,
            "near": 0.01,
            "far": 100.0,
            "image_height": 480,
            "image_width": 640,
            "look_at": [0.0, 0.0, 0.5],
            "up_direction": [0.0, 0.0, 1.0],
        }
        self.ws.send(msgspec.msgpack.encode({"type": "ViewerCameraMessage", **camera}))

    def _drain(self) -> None:
        with contextlib.suppress(ConnectionClosed, OSError):
            while True:
                self.ws.recv()

    def close(self) -> None:
        self.ws.close()
        self._reader.join(5.0)


def measure(name: str, fill_s: float, window_s: float) -> dict[str, Any]:
    from server.manager import RunManager
    from server.store import RunStore
    from server.view import ViewSettings, create_live_view

    tmp = Path(tempfile.mkdtemp(prefix="pa10-bw-"))
    store = RunStore(tmp / "runs.sqlite3")
    manager = RunManager(store, image_every=2)
    manager.start()
    view = create_live_view(manager, ViewSettings(port=0))
    watcher = Watcher(view.port)
    try:
        wait_for(lambda: view.server.get_clients(), 60, "the client to connect")
        config = preset(name, {"pace": "realtime", "duration_s": 3600.0})
        manager.submit(config, name)
        wait_for(lambda: view.state.status == "running", 120, "the run to be live")
        time.sleep(fill_s)
        sent_before = view.jacobian.sent
        rays_before = view.scene.marks.ray_bytes
        time.sleep(window_s)
        stats = view.stats()
        ray_b_s = (view.scene.marks.ray_bytes - rays_before) / window_s
        rays = view.scene.marks.rays
        plots = view.plots
        layout = plots.layout
        assert layout is not None
        arrays = sum(len(idx) + 1 for _, idx in plots._handles)
        rows = len(view.history)
        return {
            "preset": name,
            "m_x_n": f"{layout.n_features} x {layout.n}",
            "plots": len(plots._handles),
            "plot_kB_s": round(stats["plot_kB_s"], 1),
            "refresh_hz": round(plots.rate_hz(view.settings.plot_hz), 2),
            "points_per_series": len(plots._handles[0][0].data[0]),
            "one_refresh_kB": round(plots.last_bytes / 1000.0, 1),
            "unbounded_kB_s": round(rows * arrays * 8 * view.settings.plot_hz / 1000.0, 1),
            "jacobian_table_bytes": len(view.jacobian.text.encode()),
            "jacobian_updates_hz": round((view.jacobian.sent - sent_before) / window_s, 2),
            "rays": f"{rays['tracked'].count} tracked + {rays['desired'].count} desired",
            "ray_B_s": round(ray_b_s, 1),
            "ray_bytes_per_pose": round(ray_b_s / max(stats["poses_hz"], 1e-9), 1),
            "poses_hz": round(stats["poses_hz"], 1),
            "snapshots_hz": round(stats["snapshots_hz"], 1),
            "view_cpu_pct": round(stats["view_cpu_pct"], 1),
            "load_1min": round(os.getloadavg()[0], 2),
            "cpus": os.cpu_count(),
            "python": platform.python_version(),
        }
    finally:
        watcher.close()
        view.close()
        manager.shutdown()
        store.close()
        shutil.rmtree(tmp, ignore_errors=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--presets", nargs="+", default=["case3", "arm7_pose"])
    parser.add_argument("--fill", type=float, default=31.0, help="seconds before measuring")
    parser.add_argument("--window", type=float, default=5.0, help="seconds measured")
    args = parser.parse_args()
    for name in args.presets:
        print(json.dumps(measure(name, args.fill, args.window)), flush=True)


if __name__ == "__main__":
    main()
