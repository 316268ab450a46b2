"""The 3-D scene: the MJCF's own geoms, poses by forward kinematics of Snapshot.qpos, the camera."""

from __future__ import annotations

from typing import Any

import cv2
import mujoco
import numpy as np
import pytest

from server.sim.camera import project_point
from server.sim.plant import MODELS_DIR, Plant
from server.view.geoms import (
    VISIBLE_GROUPS,
    BodyPoses,
    body_poses,
    camera_spec,
    geom_world_pose,
    visual_geoms,
)
from server.view.scene import TEXTURE_FACE_WXYZ, ArmScene


def quat_mat(q: np.ndarray | tuple[float, ...]) -> np.ndarray:
    out = np.zeros(9)
    mujoco.mju_quat2Mat(out, np.asarray(q, dtype=float))
    return out.reshape(3, 3)


def moved_plant() -> Plant:
    """The run's plant after some motion of every joint."""
    plant = Plant(active_joints=(1, 2, 3, 4, 5, 6, 7))
    plant.command_velocity([10.0, -8.0, 15.0, 12.0, -20.0, 25.0, 30.0])
    plant.advance(0.5)
    return plant


def test_visual_geoms_are_the_default_visible_groups_of_the_mjcf(model: mujoco.MjModel) -> None:
    specs = visual_geoms(model)
    expected = [g for g in range(model.ngeom) if model.geom_group[g] in VISIBLE_GROUPS]
    assert [s.geom_id for s in specs] == expected
    assert all(model.geom_group[s.geom_id] != 3 for s in specs)  # no collision capsules
    kinds = {s.kind for s in specs}
    assert kinds == {"plane", "cylinder", "box"}
    for s in specs:
        np.testing.assert_allclose(s.size_m, model.geom_size[s.geom_id])
        np.testing.assert_allclose(s.pos_m, model.geom_pos[s.geom_id])
        assert not s.pos_m.flags.writeable


def test_colours_come_from_the_materials(model: mujoco.MjModel) -> None:
    by_name = {
        mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, s.geom_id): s
        for s in visual_geoms(model)
    }
    lens = by_name["camera_lens"]
    mat = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_MATERIAL, "blue")
    np.testing.assert_allclose(lens.rgba, model.mat_rgba[mat], atol=1e-6)


def test_the_marker_texture_is_the_png(model: mujoco.MjModel) -> None:
    marker = next(s for s in visual_geoms(model) if s.geom_id == model.geom("marker").id)
    assert marker.texture is not None
    png = cv2.imread(str(MODELS_DIR / "pa10" / "assets" / "marker.png"))
    np.testing.assert_array_equal(marker.texture, png)


def test_geom_poses_for_a_snapshot_match_mujoco_forward_kinematics(model: mujoco.MjModel) -> None:
    plant = moved_plant()
    mujoco.mj_forward(plant.model, plant.data)
    view_data = mujoco.MjData(model)  # the view's own copy, never the run's
    poses = body_poses(model, view_data, plant.data.qpos.copy())
    for spec in visual_geoms(model):
        pos, rot = geom_world_pose(spec, poses)
        np.testing.assert_allclose(pos, plant.data.geom_xpos[spec.geom_id], atol=1e-9)
        np.testing.assert_allclose(rot, plant.data.geom_xmat[spec.geom_id].reshape(3, 3), atol=1e-9)


def test_body_poses_rejects_a_wrong_qpos(model: mujoco.MjModel) -> None:
    with pytest.raises(ValueError, match="qpos: expected shape"):
        body_poses(model, mujoco.MjData(model), np.zeros(3))


def test_the_frustum_frame_projects_like_the_hand_camera(model: mujoco.MjModel) -> None:
    plant = moved_plant()
    m, d = plant.model, plant.data
    mujoco.mj_forward(m, d)
    cam = camera_spec(model, "hand_camera")
    poses = body_poses(model, mujoco.MjData(model), d.qpos.copy())
    r_body = quat_mat(poses.wxyz[cam.body_id])
    center = poses.pos_m[cam.body_id] + r_body @ cam.pos_m
    r_cv = r_body @ quat_mat(cam.wxyz_cv)  # columns: image right, image down, forward
    target = d.site_xpos[m.site("target_marker").id]
    # the point 0.6 m straight ahead of the camera, and the marker
    for p in (center + 0.6 * r_cv[:, 2], target):
        x, y, z = r_cv.T @ (p - center)
        f = 0.5 * 240 / np.tan(cam.fovy_rad / 2)
        uv = np.array([159.5 + f * x / z, 119.5 + f * y / z])
        np.testing.assert_allclose(uv, project_point(m, d, "hand_camera", p), atol=1e-6)


def test_camera_spec_names_a_missing_camera(model: mujoco.MjModel) -> None:
    with pytest.raises(ValueError, match="no camera named 'nope'"):
        camera_spec(model, "nope")


def test_the_marker_image_faces_the_camera_as_mujoco_renders_it(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    g = model.geom("marker").id
    r_img = data.geom_xmat[g].reshape(3, 3) @ quat_mat(TEXTURE_FACE_WXYZ)
    r_cam = data.cam_xmat[model.camera("hand_camera").id].reshape(3, 3)
    np.testing.assert_allclose(r_img[:, 0], r_cam[:, 0], atol=1e-6)  # image right
    np.testing.assert_allclose(r_img[:, 1], -r_cam[:, 1], atol=1e-6)  # image down
    cols = np.array([[0, 0, -1], [1, 0, 0], [0, -1, 0]], dtype=float)
    np.testing.assert_allclose(quat_mat(TEXTURE_FACE_WXYZ), cols, atol=1e-12)


TINY = """
<mujoco>
  <asset>
    <mesh name="tet" vertex="0 0 0  0.1 0 0  0 0.1 0  0 0 0.1"/>
  </asset>
  <worldbody>
    <geom type="plane" size="1 1 0.1" rgba="0.2 0.2 0.2 1"/>
    <body name="a">
      <joint type="hinge" axis="0 0 1"/>
      <geom type="capsule" size="0.02 0.1" rgba="1 0 0 1"/>
      <geom type="ellipsoid" size="0.02 0.03 0.04" rgba="0 1 0 0.5"/>
      <geom type="sphere" size="0.03" pos="0 0 0.2"/>
      <geom type="mesh" mesh="tet"/>
      <geom type="box" size="0.1 0.1 0.1" group="3"/>
      <camera name="cam" pos="0 0 0.3"/>
    </body>
  </worldbody>
</mujoco>
"""


def test_every_primitive_kind_is_drawn(server: Any) -> None:
    m = mujoco.MjModel.from_xml_string(TINY)
    specs = visual_geoms(m)
    assert [s.kind for s in specs] == ["plane", "capsule", "ellipsoid", "sphere", "mesh"]
    mesh = specs[-1]
    assert mesh.mesh_vertices_m is not None and mesh.mesh_faces is not None
    assert mesh.mesh_faces.shape == (4, 3)
    scene = ArmScene(server, m, camera="cam", image_size_px=(64, 48))
    d = mujoco.MjData(m)
    poses = body_poses(m, d, np.array([0.3]))
    assert scene.set_poses(poses) == 2  # world + body a, first time
    assert scene.set_poses(poses) == 0  # nothing moved
    poses2 = body_poses(m, d, np.array([0.4]))
    assert scene.set_poses(poses2) == 1
    scene.set_camera_image(np.zeros((48, 64, 3), dtype=np.uint8))


def test_frames_hold_every_pose_within_visers_rule_however_it_creeps(
    model: mujoco.MjModel,
    server: Any,
) -> None:
    # viser keeps a frame's position (or orientation) when the new one is within
    # np.allclose of it and sends only the other part: the frames must compare the next
    # pose with what viser holds, or two small steps, each within the tolerance, leave
    # the frame more than the tolerance away from the pose drawn last (a paused run then
    # shows a pose it never reaches)
    scene = ArmScene(server, model)
    poses = body_poses(model, mujoco.MjData(model), model.key("home").qpos.copy())
    scene.set_poses(poses)
    step = 0.7e-5 * np.abs(poses.pos_m) + 1e-9  # within viser's tolerance each
    turn = np.zeros_like(poses.wxyz)
    turn[:, 0] = 3e-5  # beyond it: the body is sent, its position kept by viser
    for i, q in enumerate((poses.wxyz + turn, poses.wxyz + turn), start=1):
        target = BodyPoses(poses.pos_m + i * step, q)
        scene.set_poses(target)
        for b, frame in enumerate(scene.frames.handles):
            assert np.allclose(target.pos_m[b], frame.position), (i, b)
            assert np.allclose(target.wxyz[b], frame.wxyz), (i, b)


def test_the_pa10_scene_builds_one_frame_per_body(model: mujoco.MjModel, server: Any) -> None:
    scene = ArmScene(server, model)
    assert scene.body_names[:3] == ["world", "base", "s1_link"]
    assert "target" in scene.body_names
    poses = body_poses(model, mujoco.MjData(model), model.key("home").qpos.copy())
    assert scene.set_poses(poses) == model.nbody


def test_active_joints_get_coloured_bands_labels_and_rays_to_the_board(
    model: mujoco.MjModel,
    server: Any,
) -> None:
    from server.view.decor import ACTIVE_RGB, BEYOND_RGB, HOUSING_RGB, LINK_RGB, NEAR_RGB
    from server.view.geoms import camera_pose
    from server.view.scene import MarkInput

    scene = ArmScene(server, model)
    # the white links and dark housings are drawn in the arm's colours
    housing = scene.layout.housings[1]  # S2's
    assert housing.name == "s2" and housing.body_id == model.body("s2_link").id
    s2_geoms = [g for g in scene.geoms if g.body_id == housing.body_id]
    colours = {g.geom_id: scene._colour(g) for g in s2_geoms}
    assert colours.pop(housing.geom_id) == HOUSING_RGB
    assert set(colours.values()) == {LINK_RGB}
    qpos = model.key("home").qpos.copy()
    poses = body_poses(model, mujoco.MjData(model), qpos)
    theta = np.degrees(qpos)
    marks = scene.marks
    scene.show_marks(
        poses,
        MarkInput(
            theta,
            (2, 6),
            {"w1": (47.0, 53.0)},
            np.array([160.0, 120.0]),
            np.array([160.0, 100.0]),
        ),
    )
    assert marks.bands[2].visible and tuple(marks.bands[2].color) == ACTIVE_RGB
    assert marks.bands[6].visible and tuple(marks.bands[6].color) == ACTIVE_RGB
    assert not marks.bands[1].visible and not marks.bands[4].visible
    assert marks.labels[2].text == "S2 30.0°" and marks.labels[1].text == "S1"
    theta[5] = 52.8  # W1 near its upper limit, then beyond it
    scene.show_marks(poses, MarkInput(theta, (2, 6), {"w1": (47.0, 53.0)}))
    assert tuple(marks.bands[6].color) == NEAR_RGB
    theta[5] = 53.5
    scene.show_marks(
        poses,
        MarkInput(theta, (2, 6), {"w1": (47.0, 53.0)}, None, np.array([160.0, 100.0])),
    )
    assert tuple(marks.bands[6].color) == BEYOND_RGB
    assert marks.labels[6].text == "W1 53.5° beyond 47–53°"
    # the desired ray ends on the board's marker face; no tracked point: no ray
    desired = marks.rays["desired"]
    assert desired.count == 1 and marks.rays["tracked"].count == 0
    assert desired.ends.visible and not marks.rays["tracked"].ends.visible
    origin, rot = camera_pose(scene.layout.camera, poses)
    tip = origin + rot @ np.asarray(desired.ends.points[0], dtype=float)
    face_x = poses.pos_m[model.body("target").id][0] + scene.layout.board.face_point_m[0]
    assert tip[0] == pytest.approx(face_x, abs=1e-6)
    assert tip[2] > origin[2]  # v = 100 < 120: above the optical axis


def test_every_tracked_point_gets_its_rays_in_one_batch_per_kind(
    model: mujoco.MjModel, server: Any
) -> None:
    from server.view.decor import pixel_of
    from server.view.geoms import camera_pose
    from server.view.scene import MarkInput

    scene = ArmScene(server, model)
    marks, cam = scene.marks, scene.layout.camera
    assert cam is not None
    poses = body_poses(model, mujoco.MjData(model), model.key("home").qpos)
    theta = np.degrees(model.key("home").qpos[:7])
    tracked = np.array([[150.0, 110.0], [190.0, 112.0], [np.nan, np.nan], [152.0, 150.0]])
    desired = np.array([[140.0, 100.0], [180.0, 100.0], [145.0, 140.0]])
    nodes = len(server.scene._handle_from_node_name)
    scene.show_marks(poses, MarkInput(theta, (2, 6), {}, tracked, desired))
    assert len(server.scene._handle_from_node_name) == nodes  # no node per ray
    # a ray to each point (the lost one has none), two nodes per kind
    assert marks.rays["tracked"].count == 3 and marks.rays["desired"].count == 3
    assert marks.ray_bytes == 6 * 36  # (k, 2, 3) + (k, 3) float32 for each kind
    origin, rot = camera_pose(cam, poses)
    for key, uv in (("tracked", tracked[[0, 1, 3]]), ("desired", desired)):
        batch = marks.rays[key]
        np.testing.assert_array_equal(batch.line.points[:, 0], 0.0)  # from the camera
        np.testing.assert_allclose(batch.line.points[:, 1], batch.ends.points)
        for tip, want in zip(batch.ends.points, uv, strict=True):
            world = origin + rot @ np.asarray(tip, dtype=float)
            got = pixel_of(world, origin, rot, 320, 240, cam.fovy_rad)
            np.testing.assert_allclose(got, want, atol=1e-3)  # through its pixel
    sent = marks.ray_bytes
    scene.show_marks(poses, MarkInput(theta, (2, 6), {}, tracked, desired))
    assert marks.ray_bytes == sent  # nothing moved: nothing sent
    one = MarkInput(theta, (2, 6), {}, np.array([160.0, 120.0]), np.array([160.0, 100.0]))
    scene.show_marks(poses, one)  # a one-point run: one ray of each kind
    assert marks.rays["tracked"].count == 1 and marks.rays["desired"].count == 1
    assert marks.ray_bytes == sent + 2 * 36


def test_labels_of_neighbouring_active_joints_alternate_sides() -> None:
    from itertools import pairwise

    from server.view.scene import label_anchor

    paper = {2, 6}  # S2 and W1: both to the right, the held joints to the left
    assert [label_anchor(j, paper) for j in (1, 2, 6, 7)] == [
        "center-right",
        "center-left",
        "center-left",
        "center-right",
    ]
    every = set(range(1, 8))
    sides = [label_anchor(j, every) for j in range(1, 8)]
    assert all(a != b for a, b in pairwise(sides))  # W1 ≠ W2 …
