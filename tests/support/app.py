"""The API tests' app in process: its settings, and what its caches hold."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

from server.settings import Settings


def app_settings(tmp_path: Path, **fields: Any) -> Settings:
    """Settings of an app that stores in ``tmp_path``, serves no web folder, takes runs of up
    to 600 s, flushes samples every 0.1 s and, when it shuts down, waits up to 120 s for its
    runs to stop (a safety bound: they stop in a cycle, later on a busy machine, and a run
    left to its worker would be stored ``interrupted``); ``fields`` replace or add any
    setting."""
    base: dict[str, Any] = {
        "data_dir": tmp_path,
        "web_dir": None,
        "max_duration_s": 600.0,
        "flush_every_s": 0.1,
        "shutdown_timeout_s": 120.0,
    }
    return Settings(**(base | fields))


NOTHING = {"figure": False, "rows": False, "models": False}
"""What :func:`cached` says of a run no cache holds anything of."""


def cached(client: TestClient, run_id: str) -> dict[str, bool]:
    """Which of the app process's caches of stored runs hold something of ``run_id`` (the
    figures' PNGs and rows, the validated models)."""
    from server.api.routes import runs as runs_routes

    figures = client.app.state.figures  # type: ignore[attr-defined]
    return {
        "figure": run_id in figures.cache,
        "rows": run_id in figures.rows,
        "models": run_id in runs_routes._MODELS,
    }
