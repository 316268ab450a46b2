"""The MJCF's own visual geoms and body poses, read from a MuJoCo model (no viser here)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import mujoco
import numpy as np

__all__ = [
    "VISIBLE_GROUPS",
    "BoardSpec",
    "BodyPoses",
    "CameraSpec",
    "GeomSpec",
    "JointHousing",
    "board_spec",
    "body_poses",
    "camera_pose",
    "camera_spec",
    "geom_world_pose",
    "joint_housings",
    "material_name",
    "visual_geoms",
]

VISIBLE_GROUPS: tuple[int, ...] = (0, 1, 2)
"""Geom groups MuJoCo's own viewer shows by default; the view draws exactly these."""

GeomKind = Literal["plane", "sphere", "capsule", "ellipsoid", "cylinder", "box", "mesh"]

_KINDS: dict[int, GeomKind] = {
    int(mujoco.mjtGeom.mjGEOM_PLANE): "plane",
    int(mujoco.mjtGeom.mjGEOM_SPHERE): "sphere",
    int(mujoco.mjtGeom.mjGEOM_CAPSULE): "capsule",
    int(mujoco.mjtGeom.mjGEOM_ELLIPSOID): "ellipsoid",
    int(mujoco.mjtGeom.mjGEOM_CYLINDER): "cylinder",
    int(mujoco.mjtGeom.mjGEOM_BOX): "box",
    int(mujoco.mjtGeom.mjGEOM_MESH): "mesh",
}

_DEFAULT_GEOM_RGBA = np.array([0.5, 0.5, 0.5, 1.0], dtype=np.float32)
"""MuJoCo's default geom rgba: a geom with a material and this rgba takes the material's."""


@dataclass(frozen=True)
class GeomSpec:
    """One visual geom, in the frame of the body that carries it.

    Attributes:
        geom_id: MuJoCo geom id.
        body_id: id of the body the geom is attached to.
        kind: geom type.
        size_m: MuJoCo ``geom_size`` (half-extents / radius, half-length) [m].
        pos_m: position in the body frame, shape (3,) [m].
        wxyz: orientation in the body frame (unit quaternion), shape (4,).
        rgba: colour, each in [0, 1].
        texture: for a textured box, the texture as (H, W, 3) uint8 (row 0 on
            top), drawn on the box's +x face when x is its thinnest axis; else None.
        mesh_vertices_m: for a mesh geom, (V, 3) vertices in the geom frame [m].
        mesh_faces: for a mesh geom, (F, 3) vertex indices.
    """

    geom_id: int
    body_id: int
    kind: GeomKind
    size_m: tuple[float, float, float]
    pos_m: np.ndarray
    wxyz: np.ndarray
    rgba: tuple[float, float, float, float]
    texture: np.ndarray | None = None
    mesh_vertices_m: np.ndarray | None = None
    mesh_faces: np.ndarray | None = None


@dataclass(frozen=True)
class CameraSpec:
    """A model camera, in the frame of its body, in viser's (OpenCV) convention.

    Attributes:
        body_id: id of the body carrying the camera.
        pos_m: position in the body frame, shape (3,) [m].
        wxyz_cv: orientation of the OpenCV camera frame (+z forward, +x right,
            +y down) in the body frame, shape (4,).
        fovy_rad: vertical field of view [rad].
    """

    body_id: int
    pos_m: np.ndarray
    wxyz_cv: np.ndarray
    fovy_rad: float


@dataclass(frozen=True)
class BodyPoses:
    """World poses of all bodies (row 0: the world body).

    Attributes:
        pos_m: shape (nbody, 3) [m].
        wxyz: shape (nbody, 4), unit quaternions.
    """

    pos_m: np.ndarray
    wxyz: np.ndarray


def _frozen(a: np.ndarray) -> np.ndarray:
    out = np.array(a, dtype=np.float64)
    out.setflags(write=False)
    return out


def _texture_image(model: mujoco.MjModel, tex_id: int) -> np.ndarray:
    """A 2-D texture as (H, W, 3) uint8, row 0 on top."""
    w, h = int(model.tex_width[tex_id]), int(model.tex_height[tex_id])
    nch = int(model.tex_nchannel[tex_id])
    adr = int(model.tex_adr[tex_id])
    data = np.asarray(model.tex_data[adr : adr + w * h * nch], dtype=np.uint8).reshape(h, w, nch)
    if nch == 1:
        data = np.repeat(data, 3, axis=2)
    return np.ascontiguousarray(data[:, :, :3])


def _material_texture(model: mujoco.MjModel, mat_id: int) -> int:
    """The id of the material's 2-D (RGB) texture, or -1."""
    if mat_id < 0:
        return -1
    tex_ids = np.atleast_1d(model.mat_texid[mat_id])
    role = int(mujoco.mjtTextureRole.mjTEXROLE_RGB) if tex_ids.size > 1 else 0
    tex_id = int(tex_ids[role])
    if tex_id >= 0 and model.tex_type[tex_id] == mujoco.mjtTexture.mjTEXTURE_2D:
        return tex_id
    return -1


def _geom_rgba(model: mujoco.MjModel, g: int) -> tuple[float, float, float, float]:
    """The colour MuJoCo draws a geom with (material rgba unless the geom sets its own)."""
    rgba = np.array(model.geom_rgba[g], dtype=np.float32)
    mat_id = int(model.geom_matid[g])
    if mat_id >= 0 and np.allclose(rgba, _DEFAULT_GEOM_RGBA):
        rgba = np.array(model.mat_rgba[mat_id], dtype=np.float32)
        tex_id = _material_texture(model, mat_id)
        if tex_id >= 0:  # a textured surface: tint by the texture's mean colour
            rgba[:3] *= _texture_image(model, tex_id).reshape(-1, 3).mean(axis=0) / 255.0
    r, gr, b, a = (float(v) for v in np.clip(rgba, 0.0, 1.0))
    return (r, gr, b, a)


def visual_geoms(model: mujoco.MjModel) -> list[GeomSpec]:
    """The geoms MuJoCo shows by default (groups 0–2), each in its body's frame.

    Args:
        model: a compiled MuJoCo model.

    Returns:
        One spec per drawable geom, in geom-id order. Geom types the view
        cannot draw (height fields, SDFs) are left out.
    """
    specs: list[GeomSpec] = []
    for g in range(model.ngeom):
        if int(model.geom_group[g]) not in VISIBLE_GROUPS:
            continue
        kind = _KINDS.get(int(model.geom_type[g]))
        if kind is None or model.geom_rgba[g][3] == 0.0:
            continue
        size = tuple(float(s) for s in model.geom_size[g])
        texture = None
        mat_id = int(model.geom_matid[g])
        tex_id = _material_texture(model, mat_id)
        if kind == "box" and tex_id >= 0 and np.argmin(model.geom_size[g]) == 0:
            texture = _texture_image(model, tex_id)
        verts = faces = None
        if kind == "mesh":
            mesh_id = int(model.geom_dataid[g])
            va, vn = int(model.mesh_vertadr[mesh_id]), int(model.mesh_vertnum[mesh_id])
            fa, fn = int(model.mesh_faceadr[mesh_id]), int(model.mesh_facenum[mesh_id])
            verts = _frozen(model.mesh_vert[va : va + vn])
            faces = np.array(model.mesh_face[fa : fa + fn], dtype=np.int32)
            faces.setflags(write=False)
        specs.append(
            GeomSpec(
                geom_id=g,
                body_id=int(model.geom_bodyid[g]),
                kind=kind,
                size_m=(size[0], size[1], size[2]),
                pos_m=_frozen(model.geom_pos[g]),
                wxyz=_frozen(model.geom_quat[g]),
                rgba=_geom_rgba(model, g),
                texture=texture,
                mesh_vertices_m=verts,
                mesh_faces=faces,
            )
        )
    return specs


def camera_spec(model: mujoco.MjModel, name: str) -> CameraSpec:
    """A named camera in viser's OpenCV convention.

    MuJoCo cameras look along their −z with +y up; viser's frustum looks along
    +z with +y down: the two frames differ by a half turn about x.

    Raises:
        ValueError: the model has no camera ``name``.
    """
    cam = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, name)
    if cam < 0:
        raise ValueError(f"camera: the model has no camera named {name!r}")
    flip = np.array([0.0, 1.0, 0.0, 0.0])  # half turn about x
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, np.asarray(model.cam_quat[cam], dtype=np.float64), flip)
    return CameraSpec(
        body_id=int(model.cam_bodyid[cam]),
        pos_m=_frozen(model.cam_pos[cam]),
        wxyz_cv=_frozen(q),
        fovy_rad=float(np.radians(model.cam_fovy[cam])),
    )


def body_poses(model: mujoco.MjModel, data: mujoco.MjData, qpos: np.ndarray) -> BodyPoses:
    """World poses of every body for joint positions ``qpos`` (forward kinematics only).

    Args:
        model: the view's own model.
        data: the view's own data (overwritten: never pass the run's).
        qpos: shape (nq,), e.g. ``Snapshot.qpos``.

    Returns:
        Body poses after ``mj_kinematics``.

    Raises:
        ValueError: ``qpos`` has the wrong shape.
    """
    q = np.asarray(qpos, dtype=np.float64)
    if q.shape != (model.nq,):
        raise ValueError(f"qpos: expected shape ({model.nq},), got {q.shape}")
    data.qpos[:] = q
    mujoco.mj_kinematics(model, data)
    return BodyPoses(pos_m=data.xpos.copy(), wxyz=data.xquat.copy())


def geom_world_pose(spec: GeomSpec, poses: BodyPoses) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) [m] and rotation matrix (3, 3) of a geom, composed as the view does."""
    body_rot = np.zeros(9)
    mujoco.mju_quat2Mat(body_rot, poses.wxyz[spec.body_id])
    rot_b = body_rot.reshape(3, 3)
    geom_rot = np.zeros(9)
    mujoco.mju_quat2Mat(geom_rot, spec.wxyz)
    pos = poses.pos_m[spec.body_id] + rot_b @ spec.pos_m
    return pos, rot_b @ geom_rot.reshape(3, 3)


def material_name(model: mujoco.MjModel, geom_id: int) -> str | None:
    """Name of a geom's material, or None when it has none."""
    mat = int(model.geom_matid[geom_id])
    if mat < 0:
        return None
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_MATERIAL, mat)


@dataclass(frozen=True)
class JointHousing:
    """The housing geom of a named hinge joint: where its band and label go.

    Attributes:
        joint: 1-based number of the joint in ``names`` (PA10: 1 = s1 … 7 = w2).
        name: the joint's name.
        body_id: the body the joint moves (its housing is on it).
        geom_id: the housing geom (the body's first visual cylinder), or -1 if none.
        pos_m: the housing's position in the body frame, shape (3,) [m].
        wxyz: its orientation in the body frame (cylinder axis = local z), shape (4,).
        radius_m: its radius [m]; half_length_m: its half-length [m].
        range_deg: the joint's mechanical range (min, max) [deg].
    """

    joint: int
    name: str
    body_id: int
    geom_id: int
    pos_m: np.ndarray
    wxyz: np.ndarray
    radius_m: float
    half_length_m: float
    range_deg: tuple[float, float]


def joint_housings(model: mujoco.MjModel, names: tuple[str, ...]) -> list[JointHousing]:
    """The housing of each joint in ``names`` that the model has (by joint name).

    The housing is the first visible cylinder on the joint's body (the PA10's
    ``joint_housing`` class); a joint without one gets a small ring at the joint.
    """
    out = []
    for number, name in enumerate(names, start=1):
        jid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, name)
        if jid < 0:
            continue
        body = int(model.jnt_bodyid[jid])
        lo, hi = (float(np.degrees(v)) for v in model.jnt_range[jid])
        geom = next(
            (
                g
                for g in range(model.ngeom)
                if int(model.geom_bodyid[g]) == body
                and int(model.geom_type[g]) == int(mujoco.mjtGeom.mjGEOM_CYLINDER)
                and int(model.geom_group[g]) in VISIBLE_GROUPS
            ),
            -1,
        )
        if geom >= 0:
            pos, quat = model.geom_pos[geom], model.geom_quat[geom]
            radius, half = float(model.geom_size[geom][0]), float(model.geom_size[geom][1])
        else:  # a ring about the joint axis at the joint
            axis = np.asarray(model.jnt_axis[jid], dtype=np.float64)
            quat = np.zeros(4)
            mujoco.mju_quatZ2Vec(quat, axis)
            pos, radius, half = model.jnt_pos[jid], 0.03, 0.01
        out.append(
            JointHousing(
                joint=number,
                name=name,
                body_id=body,
                geom_id=geom,
                pos_m=_frozen(pos),
                wxyz=_frozen(quat),
                radius_m=radius,
                half_length_m=half,
                range_deg=(lo, hi),
            )
        )
    return out


@dataclass(frozen=True)
class BoardSpec:
    """The target board: a thin box whose front face carries the marker.

    Attributes:
        body_id: the board's body; geom_id: the board geom.
        half_size_m: the box's half-extents (thin along x), shape (3,) [m].
        pos_m: the box's position in the body frame, shape (3,) [m].
        face_point_m: a point of the marker's face in the body frame, shape (3,) [m].
        normal: the face's outward normal in the body frame (towards the robot), shape (3,).
    """

    body_id: int
    geom_id: int
    half_size_m: np.ndarray
    pos_m: np.ndarray
    face_point_m: np.ndarray
    normal: np.ndarray


def board_spec(
    model: mujoco.MjModel, geom: str = "board", site: str = "target_marker"
) -> BoardSpec | None:
    """The target board of the scene (geom ``geom``, marker site ``site``), or None."""
    g = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, geom)
    if g < 0 or int(model.geom_type[g]) != int(mujoco.mjtGeom.mjGEOM_BOX):
        return None
    body = int(model.geom_bodyid[g])
    s = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, site)
    face = model.site_pos[s] if s >= 0 else model.geom_pos[g]
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.geom_quat[g])
    normal = -rot.reshape(3, 3)[:, 0]  # the thin axis; the face looks along −x
    return BoardSpec(
        body_id=body,
        geom_id=g,
        half_size_m=_frozen(model.geom_size[g]),
        pos_m=_frozen(model.geom_pos[g]),
        face_point_m=_frozen(face),
        normal=_frozen(normal),
    )


def camera_pose(cam: CameraSpec, poses: BodyPoses) -> tuple[np.ndarray, np.ndarray]:
    """World position (3,) [m] and rotation (3, 3) of a camera's OpenCV frame (columns:
    image right, image down, forward)."""
    body_rot = np.zeros(9)
    mujoco.mju_quat2Mat(body_rot, poses.wxyz[cam.body_id])
    rot_b = body_rot.reshape(3, 3)
    cam_rot = np.zeros(9)
    mujoco.mju_quat2Mat(cam_rot, cam.wxyz_cv)
    return poses.pos_m[cam.body_id] + rot_b @ cam.pos_m, rot_b @ cam_rot.reshape(3, 3)
