"""The PA10 MJCF models match models/pa10/README.md and frame the target in the hand camera."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from pathlib import Path

import cv2
import mujoco
import numpy as np
import pytest

MODEL_DIR = Path(__file__).resolve().parents[2] / "models" / "pa10"
SCENES = ("pa10.xml", "scene.xml")

JOINTS = ("s1", "s2", "s3", "e1", "e2", "w1", "w2")
PITCH_JOINTS = ("s2", "e1", "w1")
# models/pa10/README.md, the PA10-7C table.
RANGE_DEG = (177.0, 94.0, 174.0, 137.0, 255.0, 165.0, 255.0)
VEL_LIMIT_RAD_S = (1.0, 1.0, 2.0, 2.0, 2 * np.pi, 2 * np.pi, 2 * np.pi)
TORQUE_LIMIT_NM = (200.0, 200.0, 80.0, 80.0, 15.0, 15.0, 10.0)
LINK_MASS_KG = {
    "base": 3.04,
    "s1_link": 9.78,
    "s2_link": 8.41,
    "s3_link": 3.51,
    "e1_link": 4.31,
    "e2_link": 3.45,
    "w1_link": 1.46,
    "w2_link": 0.24,
}
ARMATURE = (0.75, 0.75, 0.2125, 0.2125, 0.00575, 0.00575, 0.00575)
# Heights above the base mounting face at the zero pose [m].
JOINT_HEIGHT_M = {"s1": 0.200, "s2": 0.317, "s3": 0.634, "e1": 0.767, "e2": 1.052, "w1": 1.247}
FLANGE_HEIGHT_M = 1.317
IMAGE_W, IMAGE_H = 320, 240


def load(name: str) -> tuple[mujoco.MjModel, mujoco.MjData]:
    """Compile a model file of models/pa10 and make its data."""
    model = mujoco.MjModel.from_xml_path(str(MODEL_DIR / name))
    return model, mujoco.MjData(model)


def at_home(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    """Reset to the home keyframe and compute positions."""
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)


def project(model: mujoco.MjModel, data: mujoco.MjData, point: np.ndarray) -> np.ndarray:
    """Pinhole projection into the hand camera's 320x240 image.

    Returns:
        Shape (3,): u [px] (right), v [px] (down), depth along the view axis [m].
    """
    cam = model.camera("hand_camera").id
    rot = data.cam_xmat[cam].reshape(3, 3)
    p_cam = rot.T @ (point - data.cam_xpos[cam])
    depth = -p_cam[2]  # MuJoCo cameras look along their -z
    focal_px = (IMAGE_H / 2) / np.tan(np.radians(model.cam_fovy[cam]) / 2)
    u = IMAGE_W / 2 + focal_px * p_cam[0] / depth
    v = IMAGE_H / 2 - focal_px * p_cam[1] / depth
    return np.array([u, v, depth])


@pytest.mark.parametrize("name", SCENES)
def test_scene_steps_two_seconds_without_warnings(name: str) -> None:
    model, data = load(name)
    assert model.opt.timestep == pytest.approx(0.001)
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    at_home(model, data)
    mujoco.mj_step(model, data, nstep=2000)
    counts = {mujoco.mjtWarning(i).name: w.number for i, w in enumerate(data.warning)}
    assert all(n == 0 for n in counts.values()), counts
    assert np.all(np.isfinite(data.qpos))
    assert data.time == pytest.approx(2.0)


@pytest.mark.parametrize("name", SCENES)
def test_render_settings(name: str) -> None:
    model, _ = load(name)
    assert model.vis.quality.shadowsize == 0
    assert model.vis.global_.offwidth >= 640
    assert model.vis.global_.offheight >= 480


def test_zero_pose_joint_heights_and_link_lengths() -> None:
    model, data = load("pa10.xml")
    mujoco.mj_kinematics(model, data)
    for name, height in JOINT_HEIGHT_M.items():
        anchor = data.xanchor[model.joint(name).id]
        np.testing.assert_allclose(anchor, [0.0, 0.0, height], atol=1e-3, err_msg=name)
    flange = data.site("flange").xpos
    np.testing.assert_allclose(flange, [0.0, 0.0, FLANGE_HEIGHT_M], atol=1e-3)
    z = {n: data.xanchor[model.joint(n).id][2] for n in ("s2", "e1", "w1")}
    assert z["s2"] == pytest.approx(0.317, abs=1e-3)  # above the base mounting face
    assert z["e1"] - z["s2"] == pytest.approx(0.450, abs=1e-3)
    assert z["w1"] - z["e1"] == pytest.approx(0.480, abs=1e-3)
    assert flange[2] - z["w1"] == pytest.approx(0.070, abs=1e-3)


def test_joint_axes_and_positive_pitch_tilts_forward() -> None:
    model, data = load("pa10.xml")
    mujoco.mj_kinematics(model, data)
    for name in JOINTS:
        axis = data.xaxis[model.joint(name).id]
        expected = [0.0, 1.0, 0.0] if name in PITCH_JOINTS else [0.0, 0.0, 1.0]
        np.testing.assert_allclose(axis, expected, atol=1e-9, err_msg=name)
    for name in PITCH_JOINTS:
        mujoco.mj_resetData(model, data)
        data.qpos[model.joint(name).qposadr[0]] = np.radians(10.0)
        mujoco.mj_kinematics(model, data)
        assert data.site("flange").xpos[0] > 0.005, name


def test_masses_armature_and_inertias() -> None:
    model, _ = load("pa10.xml")
    for name, mass in LINK_MASS_KG.items():
        assert model.body(name).mass[0] == pytest.approx(mass, abs=1e-9), name
    total = sum(model.body(name).mass[0] for name in LINK_MASS_KG)
    assert total == pytest.approx(sum(LINK_MASS_KG.values()), rel=0.01)
    assert total == pytest.approx(34.2, rel=0.01)
    armature = [model.dof_armature[model.joint(n).dofadr[0]] for n in JOINTS]
    np.testing.assert_allclose(armature, ARMATURE)
    for name in LINK_MASS_KG:
        assert np.all(model.body(name).inertia > 0), name


def test_joint_ranges_and_servo_limits() -> None:
    model, _ = load("pa10.xml")
    for i, name in enumerate(JOINTS):
        joint = model.joint(name)
        assert joint.limited[0], name
        np.testing.assert_allclose(
            np.degrees(joint.range), [-RANGE_DEG[i], RANGE_DEG[i]], atol=1e-3, err_msg=name
        )
        act = model.actuator(name)  # named after its joint
        assert act.trnid[0] == joint.id, name
        assert act.dyntype[0] == mujoco.mjtDyn.mjDYN_INTEGRATOR, name
        np.testing.assert_allclose(
            act.ctrlrange, [-VEL_LIMIT_RAD_S[i], VEL_LIMIT_RAD_S[i]], atol=1e-5
        )
        np.testing.assert_allclose(act.forcerange, [-TORQUE_LIMIT_NM[i], TORQUE_LIMIT_NM[i]])
        assert act.forcelimited[0] and act.ctrllimited[0] and act.actlimited[0], name
        np.testing.assert_allclose(act.actrange, joint.range, err_msg=name)
        assert act.gainprm[0] > 0 and act.biasprm[2] < 0, name  # kp, -kv


def test_home_keyframe_is_the_papers_posture() -> None:
    model, data = load("pa10.xml")
    key = model.key("home")
    theta = dict(zip(JOINTS, np.degrees(key.qpos), strict=True))
    for name in ("s1", "s3", "e2", "w2"):
        assert theta[name] == pytest.approx(0.0, abs=1e-6), name
    assert theta["w1"] == pytest.approx(50.0, abs=1e-3)
    assert 20.0 <= theta["s2"] <= 35.0
    assert theta["s2"] + theta["e1"] + theta["w1"] == pytest.approx(90.0, abs=1.0)
    np.testing.assert_allclose(key.act, key.qpos)
    at_home(model, data)
    view_axis = -data.cam_xmat[model.camera("hand_camera").id].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(view_axis, [1.0, 0.0, 0.0], atol=0.02)


def test_hand_camera_looks_along_the_tool_axis() -> None:
    model, data = load("pa10.xml")
    cam = model.camera("hand_camera")
    assert cam.fovy[0] == pytest.approx(45.0)
    assert model.body(cam.bodyid[0]).name == "w2_link"
    rng = np.random.default_rng(0)
    data.qpos[:] = rng.uniform(-1.0, 1.0, model.nq)
    mujoco.mj_kinematics(model, data)
    mujoco.mj_camlight(model, data)
    flange_z = data.site("flange").xmat.reshape(3, 3)[:, 2]
    view_axis = -data.cam_xmat[cam.id].reshape(3, 3)[:, 2]
    np.testing.assert_allclose(view_axis, flange_z, atol=1e-9)


def test_target_marker_projects_near_the_image_centre_at_home() -> None:
    model, data = load("scene.xml")
    assert model.body("target").mocapid[0] >= 0
    at_home(model, data)
    u, v, depth = project(model, data, data.site("target_marker").xpos)
    assert 0.6 <= depth <= 1.0
    assert abs(u - IMAGE_W / 2) < IMAGE_W / 4
    assert abs(v - IMAGE_H / 2) < IMAGE_H / 4
    marker = model.geom("marker")
    width_m = 2 * marker.size[1]
    half = np.array([0.0, width_m / 2, 0.0])  # +y is the image's left
    left = project(model, data, data.site("target_marker").xpos + half)
    right = project(model, data, data.site("target_marker").xpos - half)
    assert 40.0 <= right[0] - left[0] <= 70.0


def test_hand_camera_image_shows_the_marker_at_the_centre() -> None:
    model, data = load("scene.xml")
    at_home(model, data)
    renderer = mujoco.Renderer(model, IMAGE_H, IMAGE_W)
    try:
        renderer.update_scene(data, camera="hand_camera")
        gray = renderer.render().mean(axis=2)
    finally:
        renderer.close()
    centre = gray[IMAGE_H // 2 - 16 : IMAGE_H // 2 + 16, IMAGE_W // 2 - 16 : IMAGE_W // 2 + 16]
    dark, bright = centre < 60, centre > 190
    assert dark.mean() > 0.2 and bright.mean() > 0.2  # high-contrast pattern
    # Not periodic: the central 32x32 template matches the image at one place only.
    score = cv2.matchTemplate(
        gray.astype(np.float32), centre.astype(np.float32), cv2.TM_CCOEFF_NORMED
    )
    peak = np.unravel_index(np.argmax(score), score.shape)
    assert peak == (IMAGE_H // 2 - 16, IMAGE_W // 2 - 16)
    score[peak[0] - 8 : peak[0] + 9, peak[1] - 8 : peak[1] + 9] = -1.0
    assert score.max() < 0.7
    # The marker's dark border bounds a square of 40-70 px around the centre.
    board = gray[IMAGE_H // 2 - 40 : IMAGE_H // 2 + 40, IMAGE_W // 2 - 40 : IMAGE_W // 2 + 40]
    cols = np.flatnonzero((board < 60).any(axis=0))
    rows = np.flatnonzero((board < 60).any(axis=1))
    assert 40 <= cols[-1] - cols[0] + 1 <= 70
    assert 40 <= rows[-1] - rows[0] + 1 <= 70


def test_marker_png_is_the_aruco_marker_the_detector_looks_for() -> None:
    from server.sim.fiducial import MARKER_DICTIONARY, MARKER_ID

    png = cv2.imread(str(MODEL_DIR / "assets" / "marker.png"), cv2.IMREAD_GRAYSCALE)
    assert png.shape == (240, 240)
    padded = cv2.copyMakeBorder(png, 40, 40, 40, 40, cv2.BORDER_CONSTANT, value=255)
    dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, MARKER_DICTIONARY))
    corners, ids, _ = cv2.aruco.ArucoDetector(dictionary).detectMarkers(padded)
    assert ids is not None and ids.ravel().tolist() == [MARKER_ID]
    # ArUco's corner order starts at the PNG's top-left corner
    np.testing.assert_allclose(corners[0][0][0], [40, 40], atol=1.0)


def test_marker_corner_sites_sit_on_the_marker_face_corners() -> None:
    from server.sim.fiducial import MARKER_SITES

    model, data = load("scene.xml")
    at_home(model, data)
    g = model.geom("marker").id
    half = model.geom_size[g]
    rot = data.geom_xmat[g].reshape(3, 3)
    centre = data.site(MARKER_SITES["center"]).xpos
    # the centre site is on the face the camera sees: the geom's +x face (turned 180° about z)
    face = data.geom_xpos[g] + rot[:, 0] * half[0]
    np.testing.assert_allclose(centre, face, atol=1e-9)
    corners = np.array([data.site(MARKER_SITES[f"c{i}"]).xpos for i in range(4)])
    np.testing.assert_allclose(corners.mean(axis=0), centre, atol=1e-9)
    np.testing.assert_allclose(np.linalg.norm(corners - centre, axis=1), np.sqrt(2) * half[1])
    # c0 top left, c1 top right, c2 bottom right, c3 bottom left in the hand image at home
    uv = np.array([project(model, data, p)[:2] for p in corners])
    assert uv[0, 0] < uv[1, 0] and uv[3, 0] < uv[2, 0]  # left before right
    assert uv[0, 1] < uv[3, 1] and uv[1, 1] < uv[2, 1]  # top above bottom
