"""Offscreen RGB renderer for the hand camera, tuned for CPU (no shadows, reflections or MSAA)."""

from __future__ import annotations

from types import TracebackType

import mujoco
import numpy as np

from server.sim.camera import camera_id

__all__ = ["HandCameraRenderer"]


class HandCameraRenderer:
    """Render one named camera to an RGB array; use from one thread only.

    Shadows and reflections are switched off after every scene update and the
    offscreen buffer is created without multisampling (unless ``msaa``): on
    CPU rendering shadows alone cost ~40 ms a frame. Row 0 of the returned
    image is the top of the picture, so ``img[v, u]`` matches the ``(u, v)``
    of `server.sim.camera.project_point`.

    Args:
        model: the MuJoCo model (its ``vis.global_.offwidth/offheight`` must
            be at least ``width``/``height``).
        camera: name of the camera to render.
        width: image width [px].
        height: image height [px].
        msaa: keep the model's multisampling (``vis.quality.offsamples``).

    Attributes:
        model: the model it renders (data of this model, or of an identical copy).
        msaa: whether it renders with the model's multisampling.
    """

    def __init__(
        self,
        model: mujoco.MjModel,
        camera: str,
        width: int = 320,
        height: int = 240,
        msaa: bool = False,
    ) -> None:
        if width <= 0:
            raise ValueError(f"width must be positive, got {width}")
        if height <= 0:
            raise ValueError(f"height must be positive, got {height}")
        self._cam = camera_id(model, camera)
        self.model = model
        self.camera = camera
        self.width = width
        self.height = height
        self.msaa = bool(msaa)
        samples = model.vis.quality.offsamples
        if not msaa:
            model.vis.quality.offsamples = 0  # read only when the GL context is made
        try:
            self._renderer: mujoco.Renderer | None = mujoco.Renderer(model, height, width)
        finally:
            model.vis.quality.offsamples = samples

    def render(self, data: mujoco.MjData) -> np.ndarray:
        """Render the camera's view of ``data``'s current kinematics.

        Args:
            data: the MuJoCo data (positions as computed by the last
                ``mj_forward``/``mj_step``).

        Returns:
            Shape (height, width, 3), uint8 RGB image, row 0 at the top.

        Raises:
            RuntimeError: after `close`.
        """
        if self._renderer is None:
            raise RuntimeError("HandCameraRenderer.render called after close()")
        self._renderer.update_scene(data, camera=self._cam)
        flags = self._renderer.scene.flags
        flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
        flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        return self._renderer.render()

    def close(self) -> None:
        """Free the GL context; safe to call more than once."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> HandCameraRenderer:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
