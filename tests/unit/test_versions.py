"""software_versions(): what a run document and the report record about the software."""

from __future__ import annotations

import platform
from importlib import metadata

import cv2
import mujoco
import numpy as np
import pytest

from server import versions
from server.versions import software_versions


def test_reports_the_installed_versions_of_the_libraries_behind_the_numbers() -> None:
    found = software_versions()
    assert list(found) == ["python", "pa10-servo", "mujoco", "numpy", "opencv"]
    assert found["python"] == platform.python_version()
    assert found["numpy"] == np.__version__
    assert found["mujoco"] == mujoco.__version__
    assert found["pa10-servo"] == metadata.version("pa10-servo")
    assert cv2.__version__.split(".")[:3] == found["opencv"].split(".")[:3]


def test_the_first_installed_distribution_counts_and_a_missing_one_is_named(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    installed = {"mujoco": "3.9.0", "opencv-contrib-python": "5.0.0"}

    def fake(name: str) -> str:
        if name not in installed:
            raise metadata.PackageNotFoundError(name)
        return installed[name]

    monkeypatch.setattr(versions.metadata, "version", fake)
    found = software_versions()
    assert found["mujoco"] == "3.9.0"  # the meta package, when mujoco-core is not there
    assert found["opencv"] == "5.0.0"
    assert found["numpy"] == "not installed"
