"""Tests for the pinhole camera model and the analytic image Jacobian."""

import math

import numpy as np
import pytest

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)

# isort: split
import mujoco

from server.sim.camera import (
    CameraIntrinsics,
    CameraView,
    image_jacobian_px_per_deg,
    point_in_camera,
    project_point,
    site_id,
)

FIXED_XML = """
<mujoco>
  <worldbody>
    <camera name="down" pos="0 0 1" fovy="90"/>
    <camera name="side" pos="0 0 0" xyaxes="1 0 0 0 0 1" fovy="90"/>
    <camera name="ortho" pos="0 0 1" projection="orthographic" fovy="1"/>
    <site name="s" pos="0 0 0"/>
  </worldbody>
</mujoco>
"""

ARM_XML = """
<mujoco>
  <worldbody>
    <body name="base" pos="0 0 0.6">
      <joint name="slide" type="slide" axis="1 0 0"/>
      <geom type="sphere" size="0.02"/>
      <body name="link1">
        <joint name="j1" type="hinge" axis="0 1 0"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.15" size="0.01"/>
        <site name="on_link1" pos="0.095 0.058 -0.51"/>
        <body name="link2" pos="0 0 -0.15">
          <joint name="j2" type="hinge" axis="1 0 0"/>
          <geom type="capsule" fromto="0 0 0 0.05 0 -0.05" size="0.01"/>
          <camera name="hand" pos="0.05 0 -0.07" euler="10 -5 20" fovy="55"/>
        </body>
      </body>
    </body>
    <site name="target" pos="0.04 0.03 0.0"/>
    <site name="above" pos="0 0 2.0"/>
  </worldbody>
</mujoco>
"""


def _fixed() -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(FIXED_XML)
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    return model, data


def test_intrinsics_values() -> None:
    k = CameraIntrinsics(width=320, height=240, fovy_deg=90.0)
    assert k.f_px == pytest.approx(120.0)
    assert (k.cx, k.cy) == (159.5, 119.5)
    k60 = CameraIntrinsics(640, 480, 60.0)
    assert k60.f_px == pytest.approx(240.0 / math.tan(math.radians(30.0)))


@pytest.mark.parametrize(
    ("args", "name"),
    [((0, 240, 60.0), "width"), ((320, -1, 60.0), "height"), ((320, 240, 180.0), "fovy_deg")],
)
def test_intrinsics_validation(args: tuple[int, int, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        CameraIntrinsics(*args)


def test_from_model_reads_fovy() -> None:
    model, _ = _fixed()
    assert CameraIntrinsics.from_model(model, "down", 320, 240).fovy_deg == pytest.approx(90.0)
    with pytest.raises(ValueError, match="orthographic"):
        CameraIntrinsics.from_model(model, "ortho", 320, 240)
    with pytest.raises(ValueError, match="nope"):
        CameraIntrinsics.from_model(model, "nope", 320, 240)


def test_project_by_hand_looking_down() -> None:
    model, data = _fixed()
    # Camera 1 m above the origin looking down; image right = world +x, image up = world +y.
    uv = project_point(model, data, "down", np.array([0.1, 0.05, 0.0]))
    assert uv.shape == (2,)
    np.testing.assert_allclose(uv, [159.5 + 12.0, 119.5 - 6.0], atol=1e-9)
    np.testing.assert_allclose(
        point_in_camera(model, data, "down", np.array([0.1, 0.05, 0.0])), [0.1, 0.05, -1.0]
    )


def test_project_by_hand_rotated_camera() -> None:
    model, data = _fixed()
    # xyaxes x = world x, y = world z, so the camera looks along world +y.
    p = np.array([0.2, 2.0, 0.1])
    np.testing.assert_allclose(point_in_camera(model, data, "side", p), [0.2, 0.1, -2.0])
    uv = project_point(model, data, "side", p, width=640, height=480)
    np.testing.assert_allclose(uv, [319.5 + 240.0 * 0.1, 239.5 - 240.0 * 0.05], atol=1e-9)


def test_behind_camera_and_unknown_names() -> None:
    model, data = _fixed()
    with pytest.raises(ValueError, match="behind"):
        project_point(model, data, "down", np.array([0.0, 0.0, 2.0]))
    with pytest.raises(ValueError, match="nope"):
        point_in_camera(model, data, "nope", np.zeros(3))
    with pytest.raises(ValueError, match="nope"):
        image_jacobian_px_per_deg(model, data, "down", "nope", [0])


def _arm(q: np.ndarray) -> tuple[mujoco.MjModel, mujoco.MjData]:
    model = mujoco.MjModel.from_xml_string(ARM_XML)
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    return model, data


def _fd_jacobian(model: mujoco.MjModel, data: mujoco.MjData, dofs: list[int]) -> np.ndarray:
    q0 = data.qpos.copy()
    h = 1e-6
    cols = []
    for i in dofs:
        uv = []
        for sign in (1.0, -1.0):
            data.qpos[:] = q0
            data.qpos[i] += sign * h
            mujoco.mj_forward(model, data)
            uv.append(project_point(model, data, "hand", data.site("target").xpos))
        cols.append((uv[0] - uv[1]) / (2 * h))
    data.qpos[:] = q0
    mujoco.mj_forward(model, data)
    return np.stack(cols, axis=1) * math.pi / 180.0


@pytest.mark.parametrize(
    "q", [[0.0, 0.0, 0.0], [0.02, 0.15, -0.1], [-0.03, -0.2, 0.12], [0.01, 0.3, 0.25]]
)
def test_jacobian_matches_finite_differences(q: list[float]) -> None:
    model, data = _arm(np.array(q))
    dofs = [1, 2]  # the two hinges (qpos index == dof index here)
    jac = image_jacobian_px_per_deg(model, data, "hand", "target", dofs)
    assert jac.shape == (2, 2)
    fd = _fd_jacobian(model, data, dofs)
    assert np.abs(jac).max() > 1.0  # a meaningful, non-trivial Jacobian [px/deg]
    np.testing.assert_allclose(jac, fd, rtol=0.01, atol=0.01 * np.abs(fd).max())


def test_jacobian_column_order_and_subset() -> None:
    model, data = _arm(np.array([0.0, 0.1, -0.05]))
    full = image_jacobian_px_per_deg(model, data, "hand", "target", [0, 1, 2])
    swapped = image_jacobian_px_per_deg(model, data, "hand", "target", [2, 1])
    np.testing.assert_allclose(swapped, full[:, [2, 1]])
    assert image_jacobian_px_per_deg(model, data, "hand", "target", []).shape == (2, 0)
    with pytest.raises(ValueError, match="dofs"):
        image_jacobian_px_per_deg(model, data, "hand", "target", [3])


def test_jacobian_sign_matches_small_motion() -> None:
    model, data = _arm(np.array([0.0, 0.1, -0.05]))
    jac = image_jacobian_px_per_deg(model, data, "hand", "target", [1, 2])
    uv0 = project_point(model, data, "hand", data.site("target").xpos)
    step_deg = np.array([0.05, -0.03])
    data.qpos[1:] += np.radians(step_deg)
    mujoco.mj_forward(model, data)
    uv1 = project_point(model, data, "hand", data.site("target").xpos)
    np.testing.assert_allclose(uv1 - uv0, jac @ step_deg, rtol=0.02, atol=1e-3)


@pytest.mark.parametrize(
    "q", [[0.0, 0.0, 0.0], [0.02, 0.15, -0.1], [-0.03, -0.2, 0.12], [0.01, 0.3, 0.25]]
)
def test_camera_view_gives_the_numbers_of_project_point_and_the_image_jacobian(
    q: list[float],
) -> None:
    # the cycle uses CameraView (Python floats); fiducial.py and the benches the functions
    # (numpy): the same bits for the projection; the Jacobian to the last bits only, since
    # numpy's matrix products fuse each multiply-add and Python rounds twice
    model, data = _arm(np.array(q))
    view = CameraView(model, "hand", 320, 240)
    front, behind = site_id(model, "target"), site_id(model, "above")
    dofs = [0, 1, 2]
    uv = view.project_sites(data, [front, behind])
    jacs = view.jacobians(data, [front, behind], np.array(dofs))
    p = data.site("target").xpos
    np.testing.assert_array_equal(uv[0], project_point(model, data, "hand", p))
    np.testing.assert_array_equal(view.project(data, p), uv[0])
    expected = image_jacobian_px_per_deg(model, data, "hand", "target", dofs)
    assert jacs[0] is not None
    np.testing.assert_allclose(jacs[0], expected, rtol=1e-14, atol=1e-14 * np.abs(expected).max())
    rows = view.jacobian_rows(data, [front, behind], np.array(dofs))
    assert rows[0] is not None and rows[1] is None
    np.testing.assert_array_equal(np.array(rows[0]), jacs[0])
    # a site that the dofs move too (the view skips mj_jac only for a site they do not)
    moving = site_id(model, "on_link1")
    (jac_moving,) = view.jacobians(data, [moving], np.array(dofs))
    assert jac_moving is not None
    expected = image_jacobian_px_per_deg(model, data, "hand", "on_link1", dofs)
    # the slide and j1 move it with the camera (J_site − J_cam cancels), j2 the camera alone
    assert np.abs(expected[:, 2]).min() > 1.0
    np.testing.assert_allclose(
        jac_moving, expected, rtol=1e-14, atol=1e-14 * np.abs(expected).max()
    )
    # a point behind the camera: NaN and None in the view, an error from the functions
    assert np.isnan(uv[1]).all() and jacs[1] is None
    p_behind = data.site("above").xpos
    with pytest.raises(ValueError, match="behind"):
        project_point(model, data, "hand", p_behind)
    with pytest.raises(ValueError, match="behind"):
        view.project(data, p_behind)
    with pytest.raises(ValueError, match="behind"):
        image_jacobian_px_per_deg(model, data, "hand", "above", dofs)
