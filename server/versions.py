"""``software_versions()``: the versions that produced a result, for run documents and reports.

The paper-reproduction numbers depend on MuJoCo (contacts, servos), numpy (linear algebra)
and OpenCV (template matching); a run's exported JSON and the reproduction report record
them so that a changed number can be traced to a changed release (``constraints.txt``
pins the versions the project is tested with).
"""

from __future__ import annotations

import platform
from importlib import metadata

__all__ = ["DISTRIBUTIONS", "software_versions"]

DISTRIBUTIONS: tuple[str, ...] = ("pa10-servo", "mujoco", "numpy", "opencv-python-headless")
"""The distributions whose versions :func:`software_versions` reports, in this order."""

_OPENCV_VARIANTS = ("opencv-python-headless", "opencv-python", "opencv-contrib-python")


def _version(name: str) -> str:
    """The installed version of distribution ``name``, or ``"not installed"``."""
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "not installed"


def software_versions() -> dict[str, str]:
    """Versions of Python, pa10-servo, mujoco, numpy and OpenCV, e.g. ``{"numpy": "2.4.0"}``.

    Read from the installed distributions' metadata (no import of mujoco or cv2). OpenCV
    is reported under ``opencv-python-headless``; when only another OpenCV wheel is
    installed, that one's name and version are reported instead.
    """
    versions = {"python": platform.python_version()}
    for name in DISTRIBUTIONS:
        versions[name] = _version(name)
    if versions["opencv-python-headless"] == "not installed":
        for variant in _OPENCV_VARIANTS[1:]:
            found = _version(variant)
            if found != "not installed":
                del versions["opencv-python-headless"]
                versions[variant] = found
                break
    return versions
