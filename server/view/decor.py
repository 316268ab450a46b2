"""What the 3-D scene marks on the arm: joint labels, limit states, image rays, the framing.

Pure numpy (no viser): the scene (`server.view.scene`) draws what these functions compute.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Literal

import numpy as np

from server.sim.config import JOINT_NAMES

__all__ = [
    "ACTIVE_RGB",
    "BEYOND_RGB",
    "HOUSING_RGB",
    "LINK_RGB",
    "NEAR_FRACTION",
    "NEAR_RGB",
    "STATE_RGB",
    "JointMark",
    "LimitState",
    "frame_view",
    "joint_marks",
    "limit_state",
    "pixel_of",
    "pixel_ray",
    "ray_to_plane",
]

LINK_RGB = (238, 238, 232)
"""The PA10's white links."""
HOUSING_RGB = (40, 43, 49)
"""Its dark joint housings (and base plate): dark on a light background, the white links
light on a dark one, so the arm reads on either."""
ACTIVE_RGB = (0, 140, 255)
"""Band around the housing of an active (controlled) joint."""
NEAR_RGB = (255, 170, 0)
"""Band of an active joint near a limit of its range (amber)."""
BEYOND_RGB = (230, 30, 30)
"""Band of an active joint beyond a limit of its range (red)."""

LimitState = Literal["inactive", "ok", "near", "beyond"]
STATE_RGB: dict[str, tuple[int, int, int]] = {
    "ok": ACTIVE_RGB,
    "near": NEAR_RGB,
    "beyond": BEYOND_RGB,
}
"""Band colour of an active joint by its state (inactive joints have no band)."""

NEAR_FRACTION = 0.1
"""A joint is "near" a limit within this fraction of its range's width from either end [-]."""

_STATE_WORDS = {"near": "near", "beyond": "beyond"}


def limit_state(
    theta_deg: float, lo_deg: float, hi_deg: float, near_fraction: float = NEAR_FRACTION
) -> Literal["ok", "near", "beyond"]:
    """Where an angle sits in its range: 'beyond' outside it, 'near' within ``near_fraction``
    of the range's width from an end, else 'ok'.

    Args:
        theta_deg: the joint angle [deg].
        lo_deg, hi_deg: the range [deg], lo < hi.
        near_fraction: width of the "near" band as a fraction of hi − lo [-].
    """
    if not math.isfinite(theta_deg):
        return "beyond"
    if theta_deg < lo_deg or theta_deg > hi_deg:
        return "beyond"
    band = near_fraction * (hi_deg - lo_deg)
    if theta_deg < lo_deg + band or theta_deg > hi_deg - band:
        return "near"
    return "ok"


@dataclass(frozen=True)
class JointMark:
    """How one joint is marked in the scene.

    Attributes:
        joint: 1-based PA10 joint number.
        name: its label name (S1 … W2).
        state: 'inactive' (held joint), else its `limit_state`.
        text: the label: name and angle [deg]; for an active joint near or beyond a
            limit also that and the range, e.g. "W1 53.1° beyond 47–53°".
    """

    joint: int
    name: str
    state: LimitState
    text: str


def joint_marks(
    theta_deg: Sequence[float] | np.ndarray,
    active_joints: Sequence[int],
    task_ranges_deg: Mapping[str, tuple[float, float]],
    mechanical_ranges_deg: np.ndarray,
) -> list[JointMark]:
    """The mark of every joint for one posture.

    An active joint is judged against its Φ2 range when it has one (the range the
    task must respect, e.g. W1 47–53°), else against its mechanical range.

    Args:
        theta_deg: all 7 joint angles [deg].
        active_joints: the controlled joints, 1-based.
        task_ranges_deg: Φ2 ranges by joint name (s1 … w2) [deg].
        mechanical_ranges_deg: shape (7, 2), the model's joint ranges [deg].
    """
    marks = []
    active = {int(j) for j in active_joints}
    for j, key in enumerate(JOINT_NAMES, start=1):
        name = key.upper()
        theta = float(theta_deg[j - 1])
        angle = f"{theta:.1f}°" if math.isfinite(theta) else "?°"
        if j not in active:
            marks.append(JointMark(j, name, "inactive", f"{name} {angle}"))
            continue
        lo, hi = task_ranges_deg.get(key, tuple(float(v) for v in mechanical_ranges_deg[j - 1]))
        state = limit_state(theta, float(lo), float(hi))
        text = f"{name} {angle}"
        if state in _STATE_WORDS:
            text += f" {_STATE_WORDS[state]} {lo:g}–{hi:g}°"
        marks.append(JointMark(j, name, state, text))
    return marks


def pixel_ray(
    u_px: float, v_px: float, width_px: int, height_px: int, fovy_rad: float
) -> np.ndarray:
    """Direction (3,) of the ray through pixel (u, v), in the OpenCV camera frame
    (+x image right, +y image down, +z forward), with z = 1.

    Pixel centres sit at integers; the principal point is the image centre
    (as in `server.sim.camera.CameraIntrinsics`).
    """
    f = 0.5 * height_px / math.tan(0.5 * fovy_rad)
    return np.array([(u_px - 0.5 * (width_px - 1)) / f, (v_px - 0.5 * (height_px - 1)) / f, 1.0])


def pixel_of(
    point: np.ndarray,
    origin: np.ndarray,
    rot_cv: np.ndarray,
    width_px: int,
    height_px: int,
    fovy_rad: float,
) -> np.ndarray:
    """The pixel (u, v) [px] a world point projects to (NaN behind the camera); the inverse
    of `pixel_ray`. ``rot_cv``: the camera's OpenCV frame in the world (columns: image
    right, image down, forward)."""
    x, y, z = np.asarray(rot_cv).T @ (np.asarray(point, dtype=float) - np.asarray(origin))
    if z <= 1e-9:
        return np.full(2, np.nan)
    f = 0.5 * height_px / math.tan(0.5 * fovy_rad)
    return np.array([0.5 * (width_px - 1) + f * x / z, 0.5 * (height_px - 1) + f * y / z])


def ray_to_plane(
    origin: np.ndarray, direction: np.ndarray, plane_point: np.ndarray, plane_normal: np.ndarray
) -> float | None:
    """Parameter t ≥ 0 at which ``origin + t·direction`` meets the plane (None: never)."""
    denom = float(np.dot(plane_normal, direction))
    if abs(denom) < 1e-12:
        return None
    t = float(np.dot(plane_normal, np.asarray(plane_point) - np.asarray(origin))) / denom
    return t if t >= 0.0 else None


def _fits(
    points: np.ndarray,
    position: np.ndarray,
    basis: np.ndarray,
    tan_x: float,
    tan_y: float,
) -> tuple[bool, np.ndarray]:
    """Whether every point lies in the view cone; the centre of their image extent."""
    rel = (points - position) @ basis  # columns: right, up, forward
    depth = rel[:, 2]
    if np.any(depth <= 1e-6):
        return False, np.zeros(2)
    sx, sy = rel[:, 0] / depth / tan_x, rel[:, 1] / depth / tan_y
    inside = bool(np.all(np.abs(sx) <= 1.0) and np.all(np.abs(sy) <= 1.0))
    centre = np.array([(sx.max() + sx.min()) / 2, (sy.max() + sy.min()) / 2])
    return inside, centre


def frame_view(
    points: np.ndarray,
    direction: Sequence[float],
    *,
    fov_y_rad: float,
    aspect: float,
    fill: float = 0.9,
    up: Sequence[float] = (0.0, 0.0, 1.0),
) -> tuple[np.ndarray, np.ndarray]:
    """A camera looking along ``−direction`` that just frames ``points``.

    The camera stands on the line through the points' centre along ``direction``
    (pointing from the scene to the camera); its distance is the smallest at which
    every point lies within ``fill`` of the half-widths of the view, and its aim is
    shifted so the points' image extent is centred.

    Args:
        points: shape (N, 3), the points to frame [m].
        direction: from the scene towards the camera (any length).
        fov_y_rad: vertical field of view [rad].
        aspect: width / height of the canvas [-].
        fill: largest share of the half-width (and half-height) the points may take [-].
        up: the world's up direction.

    Returns:
        (camera position (3,) [m], look-at point (3,) [m]).
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 3)
    back = np.asarray(direction, dtype=float)
    back = back / np.linalg.norm(back)
    forward = -back
    right = np.cross(forward, np.asarray(up, dtype=float))
    right /= np.linalg.norm(right)
    cam_up = np.cross(right, forward)
    basis = np.column_stack([right, cam_up, forward])
    tan_y = fill * math.tan(0.5 * fov_y_rad)
    tan_x = tan_y * aspect
    look = (pts.max(axis=0) + pts.min(axis=0)) / 2
    radius = float(np.linalg.norm(pts - look, axis=1).max()) or 1.0

    def distance(aim: np.ndarray) -> float:
        lo, hi = 0.0, 20.0 * radius / min(tan_x, tan_y)
        for _ in range(60):  # bisection: the least distance at which every point fits
            mid = (lo + hi) / 2
            if _fits(pts, aim + back * mid, basis, tan_x, tan_y)[0]:
                hi = mid
            else:
                lo = mid
        return hi

    for _ in range(3):  # centre the points' image extent, then fit again
        d = distance(look)
        _, centre = _fits(pts, look + back * d, basis, tan_x, tan_y)
        look = look + (right * centre[0] * tan_x + cam_up * centre[1] * tan_y) * d
    return look + back * distance(look), look
