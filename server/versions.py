"""``software_versions()``: the versions that produced a result, for run documents and reports.

The paper-reproduction numbers depend on MuJoCo (contacts, servos), numpy (linear algebra)
and OpenCV (template matching); every exported run document and the reproduction report
record their versions, so that a changed number can be traced to a changed release
(``constraints.txt`` pins the versions the project is tested with).
"""

from __future__ import annotations

import platform
from importlib import metadata

__all__ = ["SOFTWARE", "software_versions"]

SOFTWARE: dict[str, tuple[str, ...]] = {
    "pa10-servo": ("pa10-servo",),
    "mujoco": ("mujoco-core", "mujoco"),
    "numpy": ("numpy",),
    "opencv": (
        "opencv-python-headless",
        "opencv-python",
        "opencv-contrib-python-headless",
        "opencv-contrib-python",
    ),
}
"""Name reported → the distributions that provide it, the first one installed wins."""

NOT_INSTALLED = "not installed"


def _version(candidates: tuple[str, ...]) -> str:
    for name in candidates:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            continue
    return NOT_INSTALLED


def software_versions() -> dict[str, str]:
    """``{"python", "pa10-servo", "mujoco", "numpy", "opencv"}`` → version strings.

    Read from the installed distributions' metadata, without importing mujoco or cv2;
    ``"not installed"`` for a missing one.
    """
    return {"python": platform.python_version()} | {
        name: _version(dists) for name, dists in SOFTWARE.items()
    }
