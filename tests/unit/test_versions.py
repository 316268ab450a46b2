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
    assert found["python"] == platform.python_version()
    assert found["numpy"] == np.__version__
    assert found["mujoco"] == mujoco.__version__
    assert found["pa10-servo"] == metadata.version("pa10-servo")
    assert cv2.__version__.split(".")[:2] == found["opencv-python-headless"].split(".")[:2]
    assert all(isinstance(v, str) and v for v in found.values())


def test_a_missing_distribution_is_named_not_installed(monkeypatch: pytest.MonkeyPatch) -> None:
    real = metadata.version

    def fake(name: str) -> str:
        if name == "mujoco":
            raise metadata.PackageNotFoundError(name)
        return real(name)

    monkeypatch.setattr(versions.metadata, "version", fake)
    assert software_versions()["mujoco"] == "not installed"


def test_another_opencv_wheel_is_reported_under_its_own_name(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    def fake(name: str) -> str:
        if name == "opencv-python":
            return "5.0.0"
        if name.startswith("opencv"):
            raise metadata.PackageNotFoundError(name)
        return "1.0"

    monkeypatch.setattr(versions.metadata, "version", fake)
    found = software_versions()
    assert found["opencv-python"] == "5.0.0"
    assert "opencv-python-headless" not in found
