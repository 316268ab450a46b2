"""The 3-D scene: the MJCF's own geoms as viser primitives, one frame per body, the hand camera."""

from __future__ import annotations

import mujoco
import numpy as np
import viser

from server.view.geoms import BodyPoses, GeomSpec, camera_spec, visual_geoms

__all__ = ["TEXTURE_FACE_WXYZ", "ArmScene", "rgb255"]

TEXTURE_FACE_WXYZ: tuple[float, float, float, float] = (0.5, -0.5, -0.5, 0.5)
"""Orientation of a box's texture image in the box frame: image right = +y, image
down = −z, seen from +x (how MuJoCo shows the target marker to the hand camera): the
rotation with columns (0, 1, 0), (0, 0, −1), (−1, 0, 0)."""


def rgb255(rgba: tuple[float, float, float, float]) -> tuple[int, int, int]:
    """An rgba in [0, 1] as an RGB triple of 0–255 integers."""
    return (round(rgba[0] * 255), round(rgba[1] * 255), round(rgba[2] * 255))


def _body_name(model: mujoco.MjModel, body_id: int) -> str:
    return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, body_id) or f"body{body_id}"


class ArmScene:
    """The model drawn in viser: a frame per body, the geoms as its children.

    Only the body frames move: `set_poses` re-sends the world pose of each body
    that moved (call it inside one ``server.atomic()`` block per frame).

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
        self.body_names = [_body_name(model, b) for b in range(model.nbody)]
        self._frames = [
            self._scene.add_frame(f"{root}/{name}", show_axes=False) for name in self.body_names
        ]
        self._sent_pos = np.full((model.nbody, 3), np.nan)
        self._sent_wxyz = np.full((model.nbody, 4), np.nan)
        self.geoms = visual_geoms(model)
        for spec in self.geoms:
            self._add_geom(spec)
        cam = camera_spec(model, camera)
        w, h = image_size_px
        self.frustum = self._scene.add_camera_frustum(
            f"{root}/{self.body_names[cam.body_id]}/{camera}",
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

    def _add_geom(self, spec: GeomSpec) -> None:
        scene = self._scene
        name = f"{self.root}/{self.body_names[spec.body_id]}/geom{spec.geom_id}"
        color = rgb255(spec.rgba)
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
        """Move the body frames to ``poses``; send only the bodies that moved.

        A pose counts as moved with viser's own rule (``np.allclose`` to the last
        one sent: rtol 1e-5, atol 1e-8); viser does not send the others either.

        Returns:
            The number of bodies whose pose was sent.
        """
        moved = 0
        for b, frame in enumerate(self._frames):
            pos, wxyz = poses.pos_m[b], poses.wxyz[b]
            if np.allclose(pos, self._sent_pos[b]) and np.allclose(wxyz, self._sent_wxyz[b]):
                continue
            frame.position = pos
            frame.wxyz = wxyz
            self._sent_pos[b] = pos
            self._sent_wxyz[b] = wxyz
            moved += 1
        return moved

    def set_camera_image(self, image: np.ndarray) -> None:
        """Show ``image`` ((H, W, 3) uint8) on the hand camera's frustum."""
        self.frustum.image = image
