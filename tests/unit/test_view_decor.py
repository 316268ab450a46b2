"""Joint marks, limit states, image rays and the default framing of the 3-D view."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from server.sim.camera import project_point
from server.sim.plant import DEFAULT_SCENE
from server.view.decor import (
    frame_view,
    joint_marks,
    limit_state,
    pixel_ray,
    ray_to_plane,
)
from server.view.geoms import body_poses, camera_pose, camera_spec

MECH = np.tile([-180.0, 180.0], (7, 1))


@pytest.mark.parametrize(
    ("theta", "state"),
    [
        (50.0, "ok"),
        (47.7, "ok"),
        (47.5, "near"),  # within 10 % of the 6° range (0.6°) of the end
        (52.5, "near"),
        (47.0, "near"),
        (53.0, "near"),
        (46.99, "beyond"),
        (53.01, "beyond"),
        (math.nan, "beyond"),
    ],
)
def test_limit_state_of_w1_in_its_paper_range(theta: float, state: str) -> None:
    assert limit_state(theta, 47.0, 53.0) == state


def test_active_joints_are_judged_by_their_task_range_else_the_mechanical_one() -> None:
    theta = np.array([0.0, 93.0, 0.0, 10.0, 0.0, 53.4, 0.0])
    mech = MECH.copy()
    mech[1] = (-94.0, 94.0)
    marks = joint_marks(theta, (2, 6), {"w1": (47.0, 53.0)}, mech)
    by_name = {m.name: m for m in marks}
    assert [m.name for m in marks] == ["S1", "S2", "S3", "E1", "E2", "W1", "W2"]
    assert by_name["S1"].state == "inactive" and by_name["S1"].text == "S1 0.0°"
    assert by_name["S2"].state == "near"  # 93° of ±94°
    assert by_name["S2"].text == "S2 93.0° near -94–94°"
    assert by_name["W1"].state == "beyond"
    assert by_name["W1"].text == "W1 53.4° beyond 47–53°"
    calm = joint_marks(np.array([0, 30.0, 0, 10, 0, 50.0, 0]), (2, 6), {"w1": (47, 53)}, mech)
    assert [m.text for m in calm if m.state != "inactive"] == ["S2 30.0°", "W1 50.0°"]


def test_a_pixel_ray_passes_through_the_point_that_projects_there() -> None:
    model = mujoco.MjModel.from_xml_path(str(DEFAULT_SCENE))
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    marker = data.site_xpos[model.site("target_marker").id].copy()
    u, v = project_point(model, data, "hand_camera", marker)
    cam = camera_spec(model, "hand_camera")
    poses = body_poses(model, mujoco.MjData(model), data.qpos.copy())
    origin, rot = camera_pose(cam, poses)
    direction = rot @ pixel_ray(u, v, 320, 240, cam.fovy_rad)
    # the marker's face: a plane x = const facing the robot
    t = ray_to_plane(origin, direction, marker, np.array([-1.0, 0.0, 0.0]))
    assert t is not None
    np.testing.assert_allclose(origin + t * direction, marker, atol=1e-9)


def test_a_ray_parallel_to_or_away_from_a_plane_never_meets_it() -> None:
    o, n = np.zeros(3), np.array([1.0, 0.0, 0.0])
    assert ray_to_plane(o, np.array([0.0, 1.0, 0.0]), np.array([1.0, 0, 0]), n) is None
    assert ray_to_plane(o, np.array([-1.0, 0.0, 0.0]), np.array([1.0, 0, 0]), n) is None
    assert ray_to_plane(o, np.array([2.0, 0.0, 0.0]), np.array([1.0, 0, 0]), n) == 0.5


def _screen(points: np.ndarray, position: np.ndarray, look: np.ndarray) -> np.ndarray:
    """Normalised screen coordinates (tan of the angles off the view axis) of points."""
    forward = (look - position) / np.linalg.norm(look - position)
    right = np.cross(forward, [0.0, 0.0, 1.0])
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    rel = points - position
    depth = rel @ forward
    return np.column_stack([rel @ right / depth, rel @ up / depth])


def test_the_framing_fits_every_point_and_fills_the_view() -> None:
    rng = np.random.default_rng(3)
    points = rng.uniform([-0.2, -0.3, 0.0], [1.3, 0.3, 1.3], size=(200, 3))
    fov, aspect, fill = math.radians(45.0), 0.6, 0.9
    position, look = frame_view(points, (-0.6, -1.0, 0.45), fov_y_rad=fov, aspect=aspect, fill=fill)
    xy = _screen(points, position, look)
    half_y = math.tan(fov / 2)
    half_x = half_y * aspect
    assert np.all(np.abs(xy[:, 0]) <= fill * half_x + 1e-9)
    assert np.all(np.abs(xy[:, 1]) <= fill * half_y + 1e-9)
    # tight: one axis is filled to the edge, and the extent is centred
    use = max(
        (xy[:, 0].max() - xy[:, 0].min()) / (2 * fill * half_x),
        (xy[:, 1].max() - xy[:, 1].min()) / (2 * fill * half_y),
    )
    assert use > 0.98
    assert abs(xy[:, 0].max() + xy[:, 0].min()) < 0.02 * half_x
    back = (position - look) / np.linalg.norm(position - look)
    np.testing.assert_allclose(
        back, np.array([-0.6, -1.0, 0.45]) / np.linalg.norm([-0.6, -1.0, 0.45])
    )
