"""Feature sources: the image point [px] seen by the controller, by projection or by vision."""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass
from typing import Protocol

import mujoco
import numpy as np

from server.sim.camera import camera_id, project_point, site_id
from server.sim.render import HandCameraRenderer
from server.sim.tracker import TemplateTracker

__all__ = ["FeatureObservation", "FeatureSource", "ProjectionSource", "VisionSource"]


@dataclass(frozen=True)
class FeatureObservation:
    """What a feature source reports for one control cycle.

    Attributes:
        xy_px: shape (2,), measured ``(u, v)`` [px] (u column, v row, pixel
            centres at integers), with the configured noise and latency.
        truth_xy_px: shape (2,), the current pinhole projection of the site
            [px], noise- and delay-free (NaN when it is behind the camera);
            ground truth for diagnostics only.
        score: tracking quality, unitless: the correlation peak for vision,
            1.0 (0.0 when lost) for projection.
        lost: True when the feature is not measured reliably.
        image: shape (H, W, 3), uint8 RGB frame the measurement came from, or
            None when no image was rendered.
    """

    xy_px: np.ndarray
    truth_xy_px: np.ndarray
    score: float
    lost: bool
    image: np.ndarray | None = None


class FeatureSource(Protocol):
    """Anything that turns the plant state into an image feature [px]."""

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Start a new run at the state in ``data`` (forward kinematics current)."""
        ...

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> FeatureObservation:
        """Measure once; call exactly once per control cycle."""
        ...

    def close(self) -> None:
        """Release resources (renderers); idempotent."""
        ...


class _NoiseDelay:
    """Gaussian pixel noise followed by a delay of N control cycles."""

    def __init__(self, noise_px: float, latency_frames: int, seed: int | None) -> None:
        if not noise_px >= 0.0:
            raise ValueError(f"noise_px must be >= 0, got {noise_px}")
        if int(latency_frames) != latency_frames or latency_frames < 0:
            raise ValueError(f"latency_frames must be an integer >= 0, got {latency_frames}")
        self.noise_px = float(noise_px)
        self.latency_frames = int(latency_frames)
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        self._rng = np.random.default_rng(self.seed)
        self._queue: deque[FeatureObservation] = deque(maxlen=self.latency_frames + 1)

    def push(self, obs: FeatureObservation, truth_now: np.ndarray) -> FeatureObservation:
        if self.noise_px > 0.0:
            noisy = obs.xy_px + self._rng.normal(0.0, self.noise_px, size=2)
            obs = FeatureObservation(noisy, obs.truth_xy_px, obs.score, obs.lost, obs.image)
        self._queue.append(obs)
        out = self._queue[0]
        return FeatureObservation(out.xy_px, truth_now, out.score, out.lost, out.image)


def _check_size(width: int, height: int) -> None:
    """Validate an image size [px]."""
    if width <= 0:
        raise ValueError(f"width must be positive, got {width}")
    if height <= 0:
        raise ValueError(f"height must be positive, got {height}")


def _truth(
    model: mujoco.MjModel, data: mujoco.MjData, cam: int, sid: int, width: int, height: int
) -> np.ndarray:
    """Projection of the site, shape (2,) [px]; NaN when behind the camera."""
    try:
        return project_point(model, data, cam, data.site_xpos[sid], width, height)
    except ValueError:
        return np.full(2, np.nan)


def _in_image(xy: np.ndarray, width: int, height: int) -> bool:
    """Whether a point, shape (2,) [px], lies on the image."""
    return bool(-0.5 <= xy[0] <= width - 0.5 and -0.5 <= xy[1] <= height - 0.5)


class _SiteSource:
    """What both sources share: camera/site ids, image size, noise/delay, a renderer."""

    def __init__(
        self,
        camera: str,
        site: str,
        *,
        width: int,
        height: int,
        noise_px: float,
        latency_frames: int,
        seed: int | None,
        renderer: HandCameraRenderer | None = None,
    ) -> None:
        _check_size(width, height)
        self.camera, self.site, self.width, self.height = camera, site, width, height
        self._pipe = _NoiseDelay(noise_px, latency_frames, seed)
        self._model: mujoco.MjModel | None = None
        self._ids = (-1, -1)
        self._renderer: HandCameraRenderer | None = None
        self._shared = renderer  # lent by the caller (a warm start): never closed here

    def _start(self, model: mujoco.MjModel, *, renderer: bool) -> None:
        """Look up the ids, (re)create the renderer if wanted, clear noise/delay.

        A lent renderer is used when it renders ``model`` (same camera and size);
        otherwise the source makes its own.

        Raises:
            ValueError: unknown camera or site.
        """
        self._ids = (camera_id(model, self.camera), site_id(model, self.site))
        if renderer and (self._renderer is None or model is not self._model):
            self.close()
            lent = self._shared
            if (
                lent is not None
                and lent.model is model
                and (lent.camera, lent.width, lent.height) == (self.camera, self.width, self.height)
            ):
                self._renderer = lent
            else:
                self._renderer = HandCameraRenderer(model, self.camera, self.width, self.height)
        self._model = model
        self._pipe.reset()

    def _truth(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        return _truth(model, data, *self._ids, self.width, self.height)

    def close(self) -> None:
        """Free the renderer, if any (a lent one stays open); a later `reset` makes a new one."""
        if self._renderer is not None:
            if self._renderer is not self._shared:
                self._renderer.close()
            self._renderer = None


class ProjectionSource(_SiteSource):
    """Ground-truth feature: the pinhole projection of a site (fast, no rendering).

    The observation is lost (score 0) while the site projects outside the
    image or lies behind the camera. Noise is added, then the result is
    delayed by ``latency_frames`` calls to `observe`; until that many calls
    have been made after `reset`, the first observation is repeated.

    Args:
        camera: camera name.
        site: name of the site to observe.
        width: image width [px].
        height: image height [px].
        noise_px: standard deviation of Gaussian noise on each of u, v [px].
        latency_frames: delay of the measurement [control cycles].
        seed: noise seed; the generator restarts from it at every `reset`.
        render_image: also render the camera image into each observation
            (slower; off by default).
        renderer: a renderer of this camera and size to use instead of making
            one (a warm start, `server.sim.resources`); the source never closes it.
    """

    def __init__(
        self,
        camera: str,
        site: str,
        *,
        width: int = 320,
        height: int = 240,
        noise_px: float = 0.0,
        latency_frames: int = 0,
        seed: int | None = None,
        render_image: bool = False,
        renderer: HandCameraRenderer | None = None,
    ) -> None:
        super().__init__(
            camera,
            site,
            width=width,
            height=height,
            noise_px=noise_px,
            latency_frames=latency_frames,
            seed=seed,
            renderer=renderer,
        )
        self.render_image = render_image

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Look up the camera and site and clear the noise/delay state.

        Raises:
            ValueError: unknown camera or site.
        """
        self._start(model, renderer=self.render_image)

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> FeatureObservation:
        """Project the site (see class doc for noise, delay and loss).

        Raises:
            RuntimeError: before `reset`.
        """
        if self._model is None:
            raise RuntimeError("ProjectionSource.observe called before reset()")
        truth = self._truth(model, data)
        visible = _in_image(truth, self.width, self.height)
        image = self._renderer.render(data) if self._renderer is not None else None
        obs = FeatureObservation(truth, truth, 1.0 if visible else 0.0, not visible, image)
        return self._pipe.push(obs, truth)


class VisionSource(_SiteSource):
    """Feature measured by template tracking in the rendered hand-camera image.

    `reset` renders a frame and grabs the template centred on the site's
    projection; `observe` renders and tracks. When the tracker loses the
    target, ``xy_px`` stays at its last good position. Noise and latency act
    as in `ProjectionSource`. Use from one thread; call `close` at the end.

    Args:
        camera: camera name.
        site: name of the site the template is centred on at reset.
        width: image width [px].
        height: image height [px].
        template_size_px: tracker template side [px].
        search_margin_px: tracker search margin [px].
        lost_threshold: tracker correlation threshold, unitless.
        noise_px: standard deviation of Gaussian noise on each of u, v [px].
        latency_frames: delay of the measurement [control cycles].
        seed: noise seed; the generator restarts from it at every `reset`.
        renderer: a renderer of this camera and size to use instead of making
            one (a warm start, `server.sim.resources`); the source never closes it.
    """

    def __init__(
        self,
        camera: str,
        site: str,
        *,
        width: int = 320,
        height: int = 240,
        template_size_px: int = 32,
        search_margin_px: int = 24,
        lost_threshold: float = 0.6,
        noise_px: float = 0.0,
        latency_frames: int = 0,
        seed: int | None = None,
        renderer: HandCameraRenderer | None = None,
    ) -> None:
        super().__init__(
            camera,
            site,
            width=width,
            height=height,
            noise_px=noise_px,
            latency_frames=latency_frames,
            seed=seed,
            renderer=renderer,
        )
        self.tracker = TemplateTracker(template_size_px, search_margin_px, lost_threshold)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Render, initialise the tracker at the site's projection, clear noise/delay.

        Raises:
            ValueError: unknown camera or site, or the site's projection too
                close to the image border (or behind the camera) for a template.
        """
        self._start(model, renderer=True)
        assert self._renderer is not None
        truth = self._truth(model, data)
        if not np.all(np.isfinite(truth)):
            raise ValueError(f"site {self.site!r} is behind camera {self.camera!r}")
        self.tracker.init(self._renderer.render(data), truth)

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> FeatureObservation:
        """Render the current frame and track the template in it.

        Raises:
            RuntimeError: before `reset` or after `close`.
        """
        if self._renderer is None:
            raise RuntimeError("VisionSource.observe called before reset() or after close()")
        image = self._renderer.render(data)
        res = self.tracker.update(image)
        truth = self._truth(model, data)
        obs = FeatureObservation(res.center_px, truth, res.score, res.lost, image)
        return self._pipe.push(obs, truth)
