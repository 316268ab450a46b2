"""The API tests' app in process: its settings."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from server.settings import Settings


def app_settings(tmp_path: Path, **fields: Any) -> Settings:
    """Settings of an app that stores in ``tmp_path``, serves no web folder, takes runs of up
    to 600 s and flushes samples every 0.1 s; ``fields`` replace or add any setting."""
    base: dict[str, Any] = {
        "data_dir": tmp_path,
        "web_dir": None,
        "max_duration_s": 600.0,
        "flush_every_s": 0.1,
    }
    return Settings(**(base | fields))
