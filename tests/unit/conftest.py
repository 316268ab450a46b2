"""Fixtures shared by the unit tests (a module's own fixture of the same name wins)."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from typing import Any

import mujoco
import pytest

from server.sim.plant import DEFAULT_SCENE
from server.store import RunStore


@pytest.fixture
def store(tmp_path: Path) -> Iterator[RunStore]:
    """A run store in the test's own folder, closed afterwards."""
    s = RunStore(tmp_path / "runs.sqlite3")
    yield s
    s.close()


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    """The PA10 scene the runs use (`server.sim.plant.DEFAULT_SCENE`)."""
    return mujoco.MjModel.from_xml_path(str(DEFAULT_SCENE))


@pytest.fixture
def server() -> Iterator[Any]:
    """A viser server on a free loopback port (for the GUI and scene handles)."""
    viser = pytest.importorskip("viser")
    s = viser.ViserServer(host="127.0.0.1", port=0, verbose=False)
    try:
        yield s
    finally:
        s.stop()
