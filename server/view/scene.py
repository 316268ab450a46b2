"""The 3-D scene: the MJCF's own geoms as viser primitives, one frame per body, the hand camera.

On top of the model: a band and a label on every active joint (its angle, amber near a
limit of its range, red beyond it), the target board's outline, and the rays from the hand
camera through every tracked and every desired image point to the board (`RayBatch`: one
line-segment node and one point-cloud node of their ends per kind, whatever the number of
points). Everything that moves is a named node under a body frame, so a browser that
replays a stored run shadows exactly these nodes with its own (`ArmOverlay`) while every
other browser sees the live run.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
import viser

from server.camera_image import ImagePoint
from server.sim.config import JOINT_NAMES
from server.view.decor import (
    HOUSING_RGB,
    LINK_RGB,
    STATE_RGB,
    JointMark,
    joint_marks,
    pixel_ray,
    ray_to_plane,
)
from server.view.geoms import (
    BoardSpec,
    BodyPoses,
    CameraSpec,
    GeomSpec,
    JointHousing,
    board_spec,
    camera_pose,
    camera_spec,
    geom_world_pose,
    material_name,
    visual_geoms,
)

__all__ = [
    "MATERIAL_RGB",
    "TEXTURE_FACE_WXYZ",
    "ArmMarks",
    "ArmOverlay",
    "ArmScene",
    "BodyFrames",
    "MarkInput",
    "RayBatch",
    "SceneLayout",
    "label_anchor",
    "ray_points",
    "rgb255",
]

TEXTURE_FACE_WXYZ: tuple[float, float, float, float] = (0.5, -0.5, -0.5, 0.5)
"""Orientation of a box's texture image in the box frame: image right = +y, image
down = −z, seen from +x (how MuJoCo shows the target marker to the hand camera): the
rotation with columns (0, 1, 0), (0, 0, −1), (−1, 0, 0)."""

MATERIAL_RGB: dict[str, tuple[int, int, int]] = {"white": LINK_RGB, "grey": HOUSING_RGB}
"""Colours the view draws some MJCF materials with: the PA10's white links and dark joint
housings, with more contrast than a lit render of the MJCF's own greys."""

TRACKED_RAY_RGB = (40, 200, 60)
"""Rays to the tracked points (green, as their crosses in the hand image)."""
DESIRED_RAY_RGB = (235, 40, 40)
"""Rays to the desired points (red, as their rings in the hand image)."""
RAY_STYLES: dict[str, tuple[tuple[int, int, int], float, float]] = {
    "tracked": (TRACKED_RAY_RGB, 0.0025, 0.018),
    "desired": (DESIRED_RAY_RGB, 0.004, 0.024),
}
"""Colour, line thickness [m] and end-dot diameter [m] of each kind of ray (a desired ray is
the thicker: where a point has converged, it shows around the tracked one)."""
BOARD_EDGE_RGB = (20, 20, 20)
"""Outline of the target board."""
RAY_FALLBACK_M = 0.8
"""Length of a ray that does not meet the board [m]."""


def label_anchor(joint: int, active: set[int] | frozenset[int]) -> str:
    """Which side of its housing a joint's label goes: an active joint's to the right, a held
    joint's to the left; an active joint with an active neighbour (joint ± 1) and an even
    number to the left too, so that neighbours (W1 and W2 with all seven joints) alternate."""
    if joint not in active:
        return "center-right"
    crowded = (joint - 1) in active or (joint + 1) in active
    return "center-right" if crowded and joint % 2 == 0 else "center-left"


def rgb255(rgba: tuple[float, float, float, float]) -> tuple[int, int, int]:
    """An rgba in [0, 1] as an RGB triple of 0–255 integers."""
    return (round(rgba[0] * 255), round(rgba[1] * 255), round(rgba[2] * 255))


def _body_name(model: mujoco.MjModel, body_id: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body_id) or f"body{body_id}"


@dataclass(frozen=True)
class SceneLayout:
    """What the marks need from the model (read once; no viser).

    Attributes:
        root: scene-tree prefix of every node.
        body_names: name of each body (index = body id).
        housings: the housing of each PA10 joint the model has.
        camera: the hand camera, or None; camera_name: its name.
        board: the target board, or None.
        mechanical_ranges_deg: shape (7, 2), each joint's range [deg] (±180 if unknown).
    """

    root: str
    body_names: tuple[str, ...]
    housings: tuple[JointHousing, ...]
    camera: CameraSpec | None
    camera_name: str
    board: BoardSpec | None
    mechanical_ranges_deg: np.ndarray

    @classmethod
    def of(cls, model: mujoco.MjModel, camera: str, root: str = "/pa10") -> SceneLayout:
        """The layout of ``model`` with hand camera ``camera``."""
        from server.view.geoms import joint_housings

        housings = tuple(joint_housings(model, JOINT_NAMES))
        ranges = np.tile([-180.0, 180.0], (len(JOINT_NAMES), 1))
        for h in housings:
            ranges[h.joint - 1] = h.range_deg
        try:
            cam: CameraSpec | None = camera_spec(model, camera)
        except ValueError:
            cam = None
        return cls(
            root=root,
            body_names=tuple(_body_name(model, b) for b in range(model.nbody)),
            housings=housings,
            camera=cam,
            camera_name=camera,
            board=board_spec(model),
            mechanical_ranges_deg=ranges,
        )

    def body_node(self, body_id: int) -> str:
        """Scene-tree name of a body's frame."""
        return f"{self.root}/{self.body_names[body_id]}"

    def camera_node(self) -> str:
        """Scene-tree name of the hand camera's frustum."""
        assert self.camera is not None
        return f"{self.body_node(self.camera.body_id)}/{self.camera_name}"


@dataclass(frozen=True)
class MarkInput:
    """One posture's marks: the joint angles and the image points to draw rays to.

    Attributes:
        theta_deg: all 7 joint angles [deg].
        active_joints: the controlled joints (1-based).
        task_ranges_deg: Φ2 ranges by joint name [deg].
        tracked_uv_px: every tracked image point (u, v), shape (p, 2) or (2,) for one [px]
            (a lost one NaN: no ray), or None.
        desired_uv_px: every desired image point known, shape (q, 2) or (2,) [px], or None.
        image_wh_px: the hand image's (width, height) [px].
    """

    theta_deg: np.ndarray
    active_joints: tuple[int, ...]
    task_ranges_deg: Mapping[str, tuple[float, float]]
    tracked_uv_px: np.ndarray | None = None
    desired_uv_px: np.ndarray | None = None
    image_wh_px: tuple[int, int] = (320, 240)


def ray_points(points: Sequence[ImagePoint]) -> tuple[np.ndarray, np.ndarray]:
    """The image points the rays go to: every tracked point (p, 2) and every desired point
    known (q ≤ p, 2) [px], in the order of ``points`` (`server.camera_image.image_points`)."""
    tracked = np.array([p.tracked_px for p in points], dtype=float).reshape(-1, 2)
    desired = [p.desired_px for p in points if p.desired_px is not None]
    return tracked, np.array(desired, dtype=float).reshape(-1, 2)


class BodyFrames:
    """One frame per body in a scene (the server's, or one browser's); only moved ones are sent.

    Args:
        scene: a scene API (``server.scene``, or ``client.scene`` to shadow the server's).
        layout: the scene layout.
    """

    def __init__(self, scene: viser.SceneApi, layout: SceneLayout) -> None:
        n = len(layout.body_names)
        self.handles = [scene.add_frame(layout.body_node(b), show_axes=False) for b in range(n)]
        self._sent_pos = np.full((n, 3), np.nan)
        self._sent_wxyz = np.full((n, 4), np.nan)

    def set_poses(self, poses: BodyPoses) -> int:
        """Move the body frames to ``poses``; send only the bodies that moved.

        A pose counts as moved with viser's own rule (``np.allclose`` to what the frame
        holds: rtol 1e-5, atol 1e-8); viser does not send the others either. What is kept
        for the next comparison is what viser holds after the assignment, not the pose
        given: viser keeps a position (or orientation) within the tolerance of its own
        and sends only the other part, and a comparison with the pose given would then
        let the frame drift from the poses by more than the tolerance, two small steps
        each within it.

        Returns:
            The number of bodies whose pose was sent.
        """
        moved = 0
        for b, frame in enumerate(self.handles):
            pos, wxyz = poses.pos_m[b], poses.wxyz[b]
            if np.allclose(pos, self._sent_pos[b]) and np.allclose(wxyz, self._sent_wxyz[b]):
                continue
            frame.position = pos
            frame.wxyz = wxyz
            self._sent_pos[b] = frame.position
            self._sent_wxyz[b] = frame.wxyz
            moved += 1
        return moved

    def remove(self) -> None:
        """Remove the frames (a shadowing browser then sees the server's again)."""
        for frame in self.handles:
            frame.remove()


def _set(handle: Any, attr: str, value: Any) -> bool:
    """Assign a node property only when it changes (each assignment is a message)."""
    if getattr(handle, attr) == value:
        return False
    setattr(handle, attr, value)
    return True


@dataclass(frozen=True)
class RayBatch:
    """Every ray of one kind (to the tracked, or to the desired points) in two scene nodes,
    children of the camera frustum: the segments camera → board, and a dot at each end.

    However many points a run has (at most its features), a frame sends one ``points``
    array to each node, (k, 2, 3) and (k, 3) float32: 36 bytes a ray.

    Attributes:
        line: the line-segment node (k segments from the camera's origin).
        ends: the point-cloud node of their ends (k points).
    """

    line: Any
    ends: Any

    @property
    def count(self) -> int:
        """The number of rays drawn (0 while hidden)."""
        return int(self.line.points.shape[0]) if self.line.visible else 0

    def show(self, tips: np.ndarray) -> int:
        """Draw a ray to each of ``tips`` ((k, 3) [m], camera frame); none: hide them.

        Returns:
            The bytes of the arrays sent (0 when nothing moved by more than 0.2 mm).
        """
        if len(tips) == 0:
            _set(self.line, "visible", False)
            _set(self.ends, "visible", False)
            return 0
        segments = np.zeros((len(tips), 2, 3), dtype=np.float32)
        segments[:, 1] = tips
        sent = 0
        old = self.line.points
        if old.shape != segments.shape or not np.allclose(old, segments, atol=2e-4):
            self.line.points = segments
            self.ends.points = np.ascontiguousarray(tips, dtype=np.float32)
            sent = segments.nbytes + tips.nbytes
        _set(self.line, "visible", True)
        _set(self.ends, "visible", True)
        return sent

    def remove(self) -> None:
        self.line.remove()
        self.ends.remove()


class ArmMarks:
    """Bands and labels on the joints, and the rays from the camera to the board.

    Args:
        scene: a scene API (the server's, or one browser's to shadow the server's marks).
        layout: the scene layout.
    """

    def __init__(self, scene: viser.SceneApi, layout: SceneLayout) -> None:
        self.layout = layout
        self.bands: dict[int, Any] = {}
        self.labels: dict[int, Any] = {}
        self.marks: list[JointMark] = []
        for h in layout.housings:
            node = layout.body_node(h.body_id)
            self.bands[h.joint] = scene.add_cylinder(
                f"{node}/band{h.joint}",
                radius=h.radius_m * 1.08 + 0.004,
                height=max(2 * h.half_length_m * 0.45, 0.014),
                color=STATE_RGB["ok"],
                position=h.pos_m,
                wxyz=h.wxyz,
                visible=False,
            )
            self.labels[h.joint] = self._add_label(scene, h, active=False)
        self.rays: dict[str, RayBatch] = {}
        """The rays to the tracked and to the desired points (none without a camera)."""
        self.ray_bytes = 0
        """Bytes of the ray arrays sent so far (the segments and their ends)."""
        if layout.camera is not None:
            cam = layout.camera_node()
            for key, (rgb, thickness, dot_m) in RAY_STYLES.items():
                line = scene.add_line_segments(
                    f"{cam}/ray_{key}",
                    np.zeros((1, 2, 3), dtype=np.float32),
                    rgb,
                    thickness=thickness,
                    visible=False,
                )
                ends = scene.add_point_cloud(
                    f"{cam}/ray_{key}_end",
                    np.zeros((1, 3), dtype=np.float32),
                    rgb,
                    point_size=dot_m,
                    point_shape="circle",
                    precision="float32",
                    visible=False,
                )
                self.rays[key] = RayBatch(line, ends)

    def _add_label(self, scene: viser.SceneApi, h: JointHousing, *, active: bool) -> Any:
        """A joint's label beside its housing: an active joint's to the right (its angle and
        state), a held joint's (its name only) to the left, so that neighbours do not overlap.
        """
        side = -(max(h.radius_m, h.half_length_m) + 0.02)
        return scene.add_label(
            f"{self.layout.body_node(h.body_id)}/label{h.joint}",
            h.name.upper(),
            position=h.pos_m + np.array([0.0, side, 0.0]),
            anchor="center-left" if active else "center-right",
            font_screen_scale=0.9 if active else 0.75,
        )

    def show(self, poses: BodyPoses, state: MarkInput) -> None:
        """Mark the joints and draw the rays for one posture (send what changed)."""
        self.marks = joint_marks(
            state.theta_deg,
            state.active_joints,
            state.task_ranges_deg,
            self.layout.mechanical_ranges_deg,
        )
        by_joint = {m.joint: m for m in self.marks}
        active_joints = {m.joint for m in self.marks if m.state != "inactive"}
        for h in self.layout.housings:
            joint, band = h.joint, self.bands[h.joint]
            mark = by_joint[joint]
            active = mark.state != "inactive"
            if active:
                _set(band, "color", STATE_RGB[mark.state])
            _set(band, "visible", active)
            label = self.labels[joint]
            _set(label, "anchor", label_anchor(joint, active_joints))
            _set(label, "font_screen_scale", 0.9 if active else 0.75)
            _set(label, "text", mark.text if active else mark.name)
        for key, uv in (("tracked", state.tracked_uv_px), ("desired", state.desired_uv_px)):
            if key in self.rays:
                tips = self.ray_tips(poses, uv, state.image_wh_px)
                self.ray_bytes += self.rays[key].show(tips)

    def ray_tips(self, poses: BodyPoses, uv: np.ndarray | None, wh: tuple[int, int]) -> np.ndarray:
        """Where the rays through image points ``uv`` ((p, 2) or (2,) [px]) end: on the
        board's plane, else `RAY_FALLBACK_M` from the camera; (k, 3) float32 [m] in the
        camera's frame, one per finite point (a lost point has none)."""
        cam = self.layout.camera
        none = np.zeros((0, 3), dtype=np.float32)
        if uv is None or cam is None:
            return none
        uv = np.asarray(uv, dtype=float).reshape(-1, 2)
        uv = uv[np.all(np.isfinite(uv), axis=1)]
        if not len(uv):
            return none
        dirs = np.array([pixel_ray(u, v, wh[0], wh[1], cam.fovy_rad) for u, v in uv])
        lengths = np.full(len(dirs), RAY_FALLBACK_M)
        board = self.layout.board
        if board is not None:
            origin, rot = camera_pose(cam, poses)
            body_rot = np.zeros(9)
            mujoco.mju_quat2Mat(body_rot, poses.wxyz[board.body_id])
            r_b = body_rot.reshape(3, 3)
            point = poses.pos_m[board.body_id] + r_b @ board.face_point_m
            normal = r_b @ board.normal
            for i, d in enumerate(dirs):
                t = ray_to_plane(origin, rot @ d, point, normal)
                if t is not None:
                    lengths[i] = t
        return np.asarray(dirs * lengths[:, None], dtype=np.float32)

    def remove(self) -> None:
        """Remove the marks (a shadowing browser then sees the server's again)."""
        for handle in [*self.bands.values(), *self.labels.values()]:
            handle.remove()
        for batch in self.rays.values():
            batch.remove()


class ArmScene:
    """The model drawn in viser: a frame per body, the geoms as its children, and the marks.

    Only the body frames and the marks change: `set_poses` re-sends the world pose of
    each body that moved, `show_marks` the bands, labels and rays that changed (call
    both inside one ``server.atomic()`` block per frame).

    Args:
        server: the viser server.
        model: the view's own MuJoCo model (not the run's).
        camera: name of the hand camera, drawn as a frustum showing its image.
        image_size_px: (width, height) of the hand image [px].
        root: scene-tree prefix of every node.
    """

    def __init__(
        self,
        server: viser.ViserServer,
        model: mujoco.MjModel,
        *,
        camera: str = "hand_camera",
        image_size_px: tuple[int, int] = (320, 240),
        root: str = "/pa10",
    ) -> None:
        self._scene = server.scene
        self.root = root
        self.layout = SceneLayout.of(model, camera, root)
        self.body_names = list(self.layout.body_names)
        self.frames = BodyFrames(self._scene, self.layout)
        self._model = model
        self.geoms = visual_geoms(model)
        for spec in self.geoms:
            self._add_geom(spec)
        self._add_board_outline()
        self.image_size_px = image_size_px
        self.frustum = add_frustum(self._scene, self.layout, image_size_px)
        self.marks = ArmMarks(self._scene, self.layout)

    def _colour(self, spec: GeomSpec) -> tuple[int, int, int]:
        name = material_name(self._model, spec.geom_id)
        return MATERIAL_RGB.get(name or "", rgb255(spec.rgba))

    def _add_board_outline(self) -> None:
        board = self.layout.board
        if board is None:
            return
        _, hy, hz = (float(v) for v in board.half_size_m)
        x = float(board.face_point_m[0]) - 0.001
        corners = [
            (x, board.pos_m[1] + sy * hy, board.pos_m[2] + sz * hz)
            for sy, sz in ((1, 1), (-1, 1), (-1, -1), (1, -1))
        ]
        segments = np.array(
            [[corners[i], corners[(i + 1) % 4]] for i in range(4)], dtype=np.float32
        )
        node = self.layout.body_node(board.body_id)
        self._scene.add_line_segments(f"{node}/outline", segments, BOARD_EDGE_RGB, thickness=0.008)
        self._scene.add_label(
            f"{node}/caption",
            "target board (marker)",
            position=(x, 0.0, board.pos_m[2] + hz + 0.03),
            anchor="bottom-center",
            font_screen_scale=0.85,
        )

    def _add_geom(self, spec: GeomSpec) -> None:
        scene = self._scene
        name = f"{self.root}/{self.body_names[spec.body_id]}/geom{spec.geom_id}"
        color = self._colour(spec)
        opacity = spec.rgba[3] if spec.rgba[3] < 1.0 else None
        p, q = spec.pos_m, spec.wxyz
        sx, sy, sz = spec.size_m
        if spec.kind == "box":
            scene.add_box(
                name,
                color=color,
                dimensions=(2 * sx, 2 * sy, 2 * sz),
                opacity=opacity,
                position=p,
                wxyz=q,
            )
            if spec.texture is not None:
                scene.add_image(
                    f"{name}/texture",
                    spec.texture,
                    render_width=2 * sy,
                    render_height=2 * sz,
                    format="png",
                    position=(sx + 2e-4, 0.0, 0.0),
                    wxyz=TEXTURE_FACE_WXYZ,
                )
        elif spec.kind == "sphere":
            scene.add_icosphere(name, radius=sx, color=color, opacity=opacity, position=p, wxyz=q)
        elif spec.kind == "ellipsoid":
            scene.add_icosphere(
                name,
                radius=1.0,
                color=color,
                scale=(sx, sy, sz),
                opacity=opacity,
                position=p,
                wxyz=q,
            )
        elif spec.kind == "cylinder":
            scene.add_cylinder(
                name, radius=sx, height=2 * sy, color=color, opacity=opacity, position=p, wxyz=q
            )
        elif spec.kind == "capsule":
            scene.add_frame(name, show_axes=False, position=p, wxyz=q)
            scene.add_cylinder(f"{name}/body", radius=sx, height=2 * sy, color=color)
            for end, z in (("top", sy), ("bottom", -sy)):
                scene.add_icosphere(f"{name}/{end}", radius=sx, color=color, position=(0.0, 0.0, z))
        elif spec.kind == "plane":
            width = 2 * sx if sx > 0 else 10.0
            height = 2 * sy if sy > 0 else 10.0
            scene.add_grid(
                name,
                width=width,
                height=height,
                plane="xy",
                cell_size=0.25,
                section_size=1.0,
                plane_color=color,
                plane_opacity=1.0,
                cell_color=(110, 130, 150),
                section_color=(170, 185, 200),
                position=p,
                wxyz=q,
            )
        elif spec.kind == "mesh":
            assert spec.mesh_vertices_m is not None and spec.mesh_faces is not None
            scene.add_mesh_simple(
                name,
                vertices=spec.mesh_vertices_m.astype(np.float32),
                faces=spec.mesh_faces.astype(np.uint32),
                color=color,
                opacity=opacity,
                position=p,
                wxyz=q,
            )

    def set_poses(self, poses: BodyPoses) -> int:
        """Move the body frames to ``poses``; send only the bodies that moved (`BodyFrames`).

        Returns:
            The number of bodies whose pose was sent.
        """
        return self.frames.set_poses(poses)

    def show_marks(self, poses: BodyPoses, state: MarkInput) -> None:
        """Bands, labels and rays for the posture ``poses`` (see `ArmMarks.show`)."""
        self.marks.show(poses, state)

    def framing_points(self, poses: BodyPoses) -> np.ndarray:
        """Points the default camera must frame: the arm, the camera frustum, the board (N, 3).

        Each geom (but the floor) adds the six extreme points of its bounding sphere;
        the frustum its far end; the board its corners.
        """
        pts: list[np.ndarray] = []
        for spec in self.geoms:
            if spec.kind == "plane":
                continue
            pos, _ = geom_world_pose(spec, poses)
            r = float(max(spec.size_m))
            pts.extend(pos + r * np.vstack([np.eye(3), -np.eye(3)]))
        if self.layout.camera is not None:
            origin, rot = camera_pose(self.layout.camera, poses)
            pts.append(origin + 0.15 * rot[:, 2])
        return np.asarray(pts, dtype=float)

    def set_camera_image(self, image: np.ndarray) -> None:
        """Show ``image`` ((H, W, 3) uint8) on the hand camera's frustum."""
        if self.frustum is not None:
            self.frustum.image = image


def add_frustum(scene: viser.SceneApi, layout: SceneLayout, image_size_px: tuple[int, int]) -> Any:
    """The hand camera as a frustum showing its image (None without a camera)."""
    cam = layout.camera
    if cam is None:
        return None
    w, h = image_size_px
    return scene.add_camera_frustum(
        layout.camera_node(),
        fov=cam.fovy_rad,
        aspect=w / h,
        scale=0.12,
        thickness=0.003,
        color=(40, 90, 200),
        image=np.full((h, w, 3), 40, dtype=np.uint8),
        format="jpeg",
        jpeg_quality=80,
        position=cam.pos_m,
        wxyz=cam.wxyz_cv,
    )


class ArmOverlay:
    """One browser's own arm: body frames, marks and camera image shadowing the server's.

    While it exists, that browser (only) sees the arm where `set_poses` puts it (a
    replay); `remove` gives it back the live arm with its latest state.

    Args:
        scene: the browser's scene API (``client.scene``).
        layout: the server scene's layout (the same node names).
        image_size_px: (width, height) of the hand image [px].
    """

    def __init__(
        self, scene: viser.SceneApi, layout: SceneLayout, image_size_px: tuple[int, int]
    ) -> None:
        self.frames = BodyFrames(scene, layout)
        self.frustum = add_frustum(scene, layout, image_size_px)
        self.marks = ArmMarks(scene, layout)

    def set_poses(self, poses: BodyPoses) -> int:
        """Move this browser's body frames (see `BodyFrames.set_poses`)."""
        return self.frames.set_poses(poses)

    def show_marks(self, poses: BodyPoses, state: MarkInput) -> None:
        """This browser's bands, labels and rays (see `ArmMarks.show`)."""
        self.marks.show(poses, state)

    def set_camera_image(self, image: np.ndarray) -> None:
        """Show ``image`` on this browser's hand camera frustum."""
        if self.frustum is not None:
            self.frustum.image = image

    def remove(self) -> None:
        """Remove every shadowing node: the browser sees the live arm again."""
        self.marks.remove()
        if self.frustum is not None:
            self.frustum.remove()
        self.frames.remove()
