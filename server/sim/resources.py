"""Warm start: the compiled model and the renderers that one thread reuses run after run.

A run needs a compiled MuJoCo model (~0.05–0.2 s) and, in vision mode, an offscreen
renderer (a GL context with the model's meshes and textures, ~0.2–0.4 s, plus a slower
first frame). A process that executes runs one after the other (a worker, a Ray task's
process) keeps one :class:`SimResources`: every run gets a fresh ``MjData`` on the same
compiled model and renders with the same renderer, so only the first run pays for them.
The numbers do not change: a run's state lives in its ``MjData``, its tracker and its
controller, all new per run (the same config gives the same rows, bit for bit).

Use from one thread, for one run at a time.
"""

from __future__ import annotations

from pathlib import Path

import mujoco

from server.sim.plant import DEFAULT_SCENE, Plant, load_model
from server.sim.render import HandCameraRenderer

__all__ = ["MAX_RENDERERS", "SimResources"]

MAX_RENDERERS = 2
"""Renderers (camera and image sizes) kept at once; the least recently used one goes."""


class SimResources:
    """A compiled scene and its renderers, kept for the next run (one run at a time).

    Args:
        scene: the MJCF scene every run of this process uses.
    """

    def __init__(self, scene: Path = DEFAULT_SCENE) -> None:
        self.scene = Path(scene)
        self._model: mujoco.MjModel | None = None
        self._renderers: dict[tuple[str, int, int, bool], HandCameraRenderer] = {}

    @property
    def model(self) -> mujoco.MjModel:
        """The compiled scene (compiled on first use)."""
        if self._model is None:
            self._model = load_model(self.scene)
        return self._model

    def plant(self, *, timestep_s: float, active_joints: tuple[int, ...] | list[int]) -> Plant:
        """A plant on the compiled model with a fresh ``MjData``, at the home keyframe."""
        return Plant(
            self.scene, timestep_s=timestep_s, active_joints=active_joints, model=self.model
        )

    def renderer(
        self, camera: str, width: int, height: int, *, msaa: bool = False
    ) -> HandCameraRenderer:
        """The renderer of ``camera`` at ``width`` × ``height`` [px] (made on first use),
        with the model's multisampling if ``msaa`` (the ArUco source's default, and any
        run with ``tracker.antialias``), else without (the template tracker's).

        At most :data:`MAX_RENDERERS` are kept (runs of many image sizes cannot pile up
        GL contexts); the caller must not close it, and must not keep it past its run.
        """
        key = (camera, width, height, bool(msaa))
        renderer = self._renderers.pop(key, None)
        if renderer is None:
            while len(self._renderers) >= MAX_RENDERERS:
                oldest = next(iter(self._renderers))
                self._renderers.pop(oldest).close()
            renderer = HandCameraRenderer(self.model, camera, width, height, msaa=msaa)
        self._renderers[key] = renderer  # now the most recently used
        return renderer

    def warm_up(self, camera: str, width: int = 320, height: int = 240) -> None:
        """Compile the model, make the usual renderer and render one frame (the slow one)."""
        renderer = self.renderer(camera, width, height)
        data = mujoco.MjData(self.model)
        mujoco.mj_forward(self.model, data)
        renderer.render(data)

    def close(self) -> None:
        """Free the renderers (their GL contexts); the model is dropped too."""
        for renderer in self._renderers.values():
            renderer.close()
        self._renderers.clear()
        self._model = None
