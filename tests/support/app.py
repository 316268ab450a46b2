"""The API tests' app in process: its settings."""

from __future__ import annotations

from pathlib import Path
from typing import Any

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
