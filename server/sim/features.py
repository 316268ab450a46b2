"""Feature sources: the image points [px] seen by the controller, by projection or by vision.

Every source reports ``p`` points (rows of ``(p, 2)`` arrays, ``(u, v)`` each): one site's
projection or several (`ProjectionSource`), the template-tracked marker centre
(`VisionSource`, the paper's), or any of the ArUco marker's centre and corners
(`ArucoSource`). Camera faults (`server.sim.config.CameraFaults`) act on every source:
a dropped frame and an occluded marker make the observation missing, a change of
light and motion blur alter the rendered image the trackers see.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Literal, Protocol, TypedDict, Unpack

import cv2
import mujoco
import numpy as np

from core.records import assemble
from core.validation import frozen
from server.sim.camera import CameraView, site_id
from server.sim.config import CameraFaults
from server.sim.fiducial import (
    MARKER_DICTIONARY,
    MARKER_ID,
    MARKER_SITES,
    POINT_NAMES,
    ArucoMarkerDetector,
)
from server.sim.render import HandCameraRenderer
from server.sim.tracker import TemplateTracker

__all__ = [
    "ArucoSource",
    "FeatureObservation",
    "FeatureSource",
    "FeatureStatus",
    "ProjectionSource",
    "SourceOptions",
    "VisionSource",
]

FeatureStatus = Literal["ok", "dropped", "occluded", "lost"]
"""``ok``: measured; ``dropped``: the camera delivered no frame; ``occluded``: the marker
was hidden (and not measured); ``lost``: the tracker did not find it."""

OCCLUDER_GRAY = 90
"""Gray level of the occluder drawn over the marker [0-255]."""


@dataclass(frozen=True)
class FeatureObservation:
    """What a feature source reports for one control cycle.

    Attributes:
        points_px: shape (p, 2), measured ``(u, v)`` of the source's points [px]
            (u column, v row, pixel centres at integers), with the configured
            noise and latency; the last good values while not ``ok``.
        truth_px: shape (p, 2), the current pinhole projection of the same
            points [px], noise- and delay-free (NaN behind the camera);
            ground truth for diagnostics only.
        score: tracking quality, unitless: the correlation peak (template), the
            cell match (ArUco), 1.0 (0.0 when lost) for projection.
        status: see `FeatureStatus`.
        image: shape (H, W, 3), uint8 RGB frame the measurement came from (as
            the tracker saw it, faults included), or None when none was rendered.
        reason: why the observation is not ``ok`` (None when it is).
    """

    points_px: np.ndarray
    truth_px: np.ndarray
    score: float
    status: FeatureStatus = "ok"
    image: np.ndarray | None = None
    reason: str | None = None

    @property
    def lost(self) -> bool:
        """True when the features are not measured in this cycle (any status but ``ok``)."""
        return self.status != "ok"

    @property
    def xy_px(self) -> np.ndarray:
        """Shape (2,), the first point's measured ``(u, v)`` [px]."""
        return np.asarray(self.points_px[0])

    @property
    def truth_xy_px(self) -> np.ndarray:
        """Shape (2,), the first point's projection [px]."""
        return np.asarray(self.truth_px[0])


def _observation(
    points_px: np.ndarray,
    truth_px: np.ndarray,
    score: float,
    status: FeatureStatus,
    image: np.ndarray | None,
    reason: str | None = None,
) -> FeatureObservation:
    """``FeatureObservation(...)`` in the per-cycle form (:func:`core.records.assemble`)."""
    return assemble(
        FeatureObservation,
        {
            "points_px": points_px,
            "truth_px": truth_px,
            "score": score,
            "status": status,
            "image": image,
            "reason": reason,
        },
    )


class FeatureSource(Protocol):
    """Anything that turns the plant state into image points [px]."""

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
        if self.noise_px > 0.0 and obs.status == "ok":
            noisy = obs.points_px + self._rng.normal(0.0, self.noise_px, size=obs.points_px.shape)
            obs = replace(obs, points_px=frozen(noisy))  # queued: a later cycle's input
        self._queue.append(obs)
        delayed = self._queue[0]
        if delayed.truth_px is truth_now:  # no delay: it is this cycle's own observation
            return delayed
        return replace(delayed, truth_px=truth_now)


class _Faults:
    """The camera faults of one run: a seeded drop generator and the image effects."""

    def __init__(self, faults: CameraFaults | None, seed: int | None) -> None:
        self.faults = faults or CameraFaults()
        self.seed = seed
        self.reset()

    def reset(self) -> None:
        # its own stream: the same drops whatever the noise settings
        self._rng = np.random.default_rng([0xD209, self.seed or 0])
        self._last_centre: np.ndarray | None = None
        self._drops = self.faults.drop_probability > 0.0
        self._occlusions = bool(self.faults.occlusions)

    def dropped(self) -> bool:
        """Draw whether this cycle's frame is dropped (one draw per cycle)."""
        return self._drops and self._rng.random() < self.faults.drop_probability

    def occluded(self, t_s: float) -> bool:
        return self._occlusions and self.faults.occluded(t_s)

    def apply(self, image: np.ndarray, t_s: float, marker: Callable[[], np.ndarray]) -> np.ndarray:
        """The image as the camera delivers it: blur, light, occluder (in that order).

        Args:
            image: (H, W, 3) uint8 render.
            t_s: simulated time [s].
            marker: gives the (5, 2) projection of the marker's centre and corners [px];
                called only when blur or an occlusion needs it.
        """
        f = self.faults
        out = image
        occluded = self.occluded(t_s)
        if f.motion_blur <= 0.0 and not occluded:  # nothing needs the marker's position
            gain = f.light_gain(t_s)
            if gain != 1.0:
                out = np.clip(out.astype(np.float32) * gain, 0, 255).astype(np.uint8)
            return out
        marker_px = marker()
        centre = marker_px[0]
        if f.motion_blur > 0.0 and self._last_centre is not None and np.all(np.isfinite(centre)):
            out = _smear(out, f.motion_blur * (centre - self._last_centre))
        self._last_centre = centre.copy() if np.all(np.isfinite(centre)) else None
        gain = f.light_gain(t_s)
        if gain != 1.0:
            out = np.clip(out.astype(np.float32) * gain, 0, 255).astype(np.uint8)
        if occluded and np.all(np.isfinite(marker_px)):
            corners = marker_px[1:]
            grown = centre + 1.3 * (corners - centre)  # a little larger than the marker
            out = out.copy()
            cv2.fillConvexPoly(out, np.round(grown).astype(np.int32), (OCCLUDER_GRAY,) * 3)
        return out


def _smear(image: np.ndarray, shift_px: np.ndarray) -> np.ndarray:
    """Average of the image shifted along ``shift_px`` (centred): linear motion blur."""
    length = float(np.hypot(*shift_px))
    if length < 0.5:
        return image
    n = min(32, max(2, math.ceil(length) + 1))
    h, w = image.shape[:2]
    acc = np.zeros(image.shape, dtype=np.float32)
    for s in np.linspace(-0.5, 0.5, n):
        m = np.array([[1.0, 0.0, s * shift_px[0]], [0.0, 1.0, s * shift_px[1]]])
        acc += cv2.warpAffine(image, m, (w, h), borderMode=cv2.BORDER_REPLICATE)
    return np.asarray(acc / n, dtype=np.float32).round().astype(np.uint8)


def _check_size(width: int, height: int) -> None:
    """Validate an image size [px]."""
    if width <= 0:
        raise ValueError(f"width must be positive, got {width}")
    if height <= 0:
        raise ValueError(f"height must be positive, got {height}")


def _in_image(xy: np.ndarray, width: int, height: int) -> bool:
    """Whether every point, shape (p, 2) [px], lies on the image (a NaN does not)."""
    u_max, v_max = width - 0.5, height - 0.5
    return all(-0.5 <= u <= u_max and -0.5 <= v <= v_max for u, v in xy.tolist())


class _Options(TypedDict, total=False):
    width: int
    height: int
    noise_px: float
    latency_frames: int
    seed: int | None
    faults: CameraFaults | None
    renderer: HandCameraRenderer | None


class SourceOptions(_Options, total=False):
    """The keyword arguments every feature source takes (see `_SiteSource`)."""

    antialias: bool


class _SiteSource:
    """What all sources share: camera/site ids, image size, noise/delay, faults, a renderer.

    Args:
        camera: camera name.
        sites: the site, or sites, whose projection is the ground truth (one point each).
        width: image width [px].
        height: image height [px].
        noise_px: standard deviation of Gaussian noise on each of u, v [px].
        latency_frames: delay of the measurement [control cycles].
        seed: noise and drop seed; the generators restart from it at every `reset`.
        faults: camera faults (none by default).
        marker_sites: the marker's centre and corner sites (where an occluder is drawn,
            and what blur follows); without them, occlusions draw nothing.
        antialias: render with multisampling (when rendering at all).
        renderer: a renderer of this camera and size to use instead of making one (a
            warm start, `server.sim.resources`); the source never closes it.
    """

    def __init__(
        self,
        camera: str,
        sites: str | Sequence[str],
        *,
        width: int = 320,
        height: int = 240,
        noise_px: float = 0.0,
        latency_frames: int = 0,
        seed: int | None = None,
        faults: CameraFaults | None = None,
        marker_sites: Sequence[str] | None = None,
        antialias: bool = False,
        renderer: HandCameraRenderer | None = None,
    ) -> None:
        _check_size(width, height)
        self.camera, self.width, self.height = camera, width, height
        self.sites = [sites] if isinstance(sites, str) else list(sites)
        if not self.sites:
            raise ValueError("sites: need at least one site")
        self.site = self.sites[0]
        self.antialias = antialias
        self._marker_sites = list(marker_sites) if marker_sites is not None else None
        self._pipe = _NoiseDelay(noise_px, latency_frames, seed)
        self._faults = _Faults(faults, seed)
        self._model: mujoco.MjModel | None = None
        self._view: CameraView | None = None
        self._sids: list[int] = []
        self._marker_sids: list[int] | None = None
        self._renderer: HandCameraRenderer | None = None
        self._shared = renderer  # lent by the caller (a warm start): never closed here
        self._last: np.ndarray | None = None

    def _start(self, model: mujoco.MjModel, *, renderer: bool) -> None:
        """Look up the ids, (re)create the renderer if wanted, clear noise/delay/faults.

        A lent renderer is used when it renders ``model`` (same camera, size and
        multisampling); otherwise the source makes its own.

        Raises:
            ValueError: unknown camera or site.
        """
        self._view = CameraView(model, self.camera, self.width, self.height)
        self._sids = [site_id(model, s) for s in self.sites]
        self._marker_sids = None
        if self._marker_sites is not None:
            self._marker_sids = [site_id(model, s) for s in self._marker_sites]
        if renderer and (self._renderer is None or model is not self._model):
            self.close()
            lent = self._shared
            if (
                lent is not None
                and lent.model is model
                and (lent.camera, lent.width, lent.height, lent.msaa)
                == (self.camera, self.width, self.height, self.antialias)
            ):
                self._renderer = lent
            else:
                self._renderer = HandCameraRenderer(
                    model, self.camera, self.width, self.height, msaa=self.antialias
                )
        self._model = model
        self._pipe.reset()
        self._faults.reset()
        self._last = None

    def _project(self, data: mujoco.MjData, sids: list[int]) -> np.ndarray:
        assert self._view is not None
        return self._view.project_sites(data, sids)

    def _truth(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Projection of the source's sites, shape (p, 2) [px], read-only (observations and
        snapshots share it); NaN behind the camera."""
        return frozen(self._project(data, self._sids))

    def _marker(self, model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
        """Projection of the marker's centre and corners (5, 2) [px], for the occluder."""
        if self._marker_sids is None:
            return np.full((5, 2), np.nan)
        return self._project(data, self._marker_sids)

    def _missing(self, status: FeatureStatus, reason: str, truth: np.ndarray) -> FeatureObservation:
        held = self._last if self._last is not None else truth
        return FeatureObservation(frozen(held.copy()), truth, 0.0, status, None, reason)

    def _deliver(self, obs: FeatureObservation, truth: np.ndarray) -> FeatureObservation:
        if obs.status == "ok":
            points = obs.points_px  # kept as it is when read-only (no one can change it)
            self._last = points if not points.flags.writeable else points.copy()
        return self._pipe.push(obs, truth)

    def close(self) -> None:
        """Free the renderer, if any (a lent one stays open); a later `reset` makes a new one."""
        if self._renderer is not None:
            if self._renderer is not self._shared:
                self._renderer.close()
            self._renderer = None


class ProjectionSource(_SiteSource):
    """Ground-truth features: the pinhole projection of one or more sites (no rendering).

    The observation is ``lost`` (score 0) while a site projects outside the
    image or lies behind the camera, ``dropped`` on a dropped frame and
    ``occluded`` during an occlusion (light and blur do not act here). Noise is
    added, then the result is delayed by ``latency_frames`` calls to `observe`;
    until that many calls have been made after `reset`, the first observation
    is repeated.

    Args:
        camera: camera name.
        sites: name of the site to observe, or several (one point each).
        render_image: also render the camera image into each observation
            (slower; off by default).
        options: width, height [px], noise_px [px], latency_frames, seed, faults,
            antialias, renderer: see `_SiteSource`.
    """

    def __init__(
        self,
        camera: str,
        sites: str | Sequence[str],
        *,
        render_image: bool = False,
        **options: Unpack[SourceOptions],
    ) -> None:
        super().__init__(camera, sites, **options)
        self.render_image = render_image

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Look up the camera and sites and clear the noise/delay/fault state.

        Raises:
            ValueError: unknown camera or site.
        """
        self._start(model, renderer=self.render_image)

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> FeatureObservation:
        """Project the sites (see class doc for noise, delay, faults and loss).

        Raises:
            RuntimeError: before `reset`.
        """
        if self._model is None:
            raise RuntimeError("ProjectionSource.observe called before reset()")
        truth = self._truth(model, data)
        if self._faults.dropped():
            return self._deliver(self._missing("dropped", "frame dropped", truth), truth)
        image = self._renderer.render(data) if self._renderer is not None else None
        if self._faults.occluded(data.time):
            obs = self._missing("occluded", "marker occluded", truth)
            obs = replace(obs, image=image)
        elif not _in_image(truth, self.width, self.height):
            obs = FeatureObservation(
                truth, truth, 0.0, "lost", image, "the target point left the image"
            )
        else:
            obs = _observation(truth, truth, 1.0, "ok", image)
        return self._deliver(obs, truth)


class _ImageSource(_SiteSource):
    """A source that measures its points in the rendered hand image (template, ArUco).

    `observe` renders the frame, applies the camera faults and hands the image to
    :meth:`_measure`; a dropped frame is reported without rendering.
    """

    def _measure(
        self, model: mujoco.MjModel, data: mujoco.MjData, frame: np.ndarray, truth: np.ndarray
    ) -> FeatureObservation:
        """The observation of one rendered ``frame`` (faults applied)."""
        raise NotImplementedError

    def observe(self, model: mujoco.MjModel, data: mujoco.MjData) -> FeatureObservation:
        """Render the current frame (with its faults) and measure the points in it.

        Raises:
            RuntimeError: before `reset` or after `close`.
        """
        if self._renderer is None:
            name = type(self).__name__
            raise RuntimeError(f"{name}.observe called before reset() or after close()")
        truth = self._truth(model, data)
        if self._faults.dropped():
            return self._deliver(self._missing("dropped", "frame dropped", truth), truth)
        image = self._renderer.render(data)
        frame = self._faults.apply(image, data.time, lambda: self._marker(model, data))
        return self._deliver(self._measure(model, data, frame, truth), truth)

    def _not_measured(
        self,
        points: np.ndarray,
        truth: np.ndarray,
        score: float,
        frame: np.ndarray,
        why: str,
        t_s: float,
    ) -> FeatureObservation:
        """The observation of a frame in which the points were not found: ``occluded``
        during an occlusion, else ``lost``; ``points`` are the held ones."""
        if self._faults.occluded(t_s):
            return FeatureObservation(
                points, truth, score, "occluded", frame, f"marker occluded ({why})"
            )
        return FeatureObservation(points, truth, score, "lost", frame, why)


class VisionSource(_ImageSource):
    """The marker centre measured by template tracking in the rendered hand image (the paper's).

    `reset` renders a frame and grabs the template centred on the site's
    projection; `observe` renders and tracks. When the tracker loses the
    target, the point stays at its last good position. Noise and latency act
    as in `ProjectionSource`. Use from one thread; call `close` at the end.

    Args:
        camera: camera name.
        site: name of the site the template is centred on at reset.
        template_size_px: tracker template side [px].
        search_margin_px: tracker search margin [px].
        lost_threshold: tracker correlation threshold, unitless.
        marker_sites: the marker's centre and corner sites (where an occluder
            is drawn); without them, occlusions draw nothing.
        options: width, height [px], noise_px [px], latency_frames, seed, faults,
            antialias, renderer: see `_SiteSource`.
    """

    def __init__(
        self,
        camera: str,
        site: str,
        *,
        template_size_px: int = 32,
        search_margin_px: int = 24,
        lost_threshold: float = 0.6,
        marker_sites: Sequence[str] | None = None,
        **options: Unpack[SourceOptions],
    ) -> None:
        super().__init__(camera, site, marker_sites=marker_sites, **options)
        self.tracker = TemplateTracker(template_size_px, search_margin_px, lost_threshold)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Render, initialise the tracker at the site's projection, clear noise/delay/faults.

        Raises:
            ValueError: unknown camera or site, or the site's projection too
                close to the image border (or behind the camera) for a template.
        """
        self._start(model, renderer=True)
        assert self._renderer is not None
        truth = self._truth(model, data)[0]
        if not np.all(np.isfinite(truth)):
            raise ValueError(f"site {self.site!r} is behind camera {self.camera!r}")
        self.tracker.init(self._renderer.render(data), truth)

    def _measure(
        self, model: mujoco.MjModel, data: mujoco.MjData, frame: np.ndarray, truth: np.ndarray
    ) -> FeatureObservation:
        res = self.tracker.update(frame)
        point = res.center_px.reshape(1, 2)
        if not res.lost:
            return _observation(point, truth, res.score, "ok", frame)
        why = f"tracker score {res.score:.3f}, threshold {self.tracker.lost_threshold:g}"
        return self._not_measured(point, truth, res.score, frame, why, data.time)


class ArucoSource(_ImageSource):
    """Marker points measured by ArUco detection in the rendered hand image.

    Every frame is searched for the marker (`server.sim.fiducial`): no template,
    so rotation and scale do not matter. The observation is ``lost`` when the
    marker is not found (out of view, partly outside the image, too blurred)
    or its cell score is below ``lost_threshold``; the points then stay at
    their last good values. Noise and latency act as in `ProjectionSource`.

    Args:
        camera: camera name.
        points: marker points to report, names of `POINT_NAMES` (rows in order).
        lost_threshold: lowest acceptable cell score, unitless in [0, 1].
        marker_id: the marker's id; dictionary: its ArUco dictionary.
        antialias: render with multisampling (on by default: the corners are
            located on edges, which aliasing quantises to half a pixel).
        options: width, height [px], noise_px [px], latency_frames, seed, faults,
            renderer: see `_SiteSource`.
    """

    def __init__(
        self,
        camera: str,
        points: Sequence[str] = POINT_NAMES,
        *,
        lost_threshold: float = 0.6,
        marker_id: int = MARKER_ID,
        dictionary: str = MARKER_DICTIONARY,
        antialias: bool = True,
        **options: Unpack[_Options],
    ) -> None:
        unknown = [p for p in points if p not in POINT_NAMES]
        if unknown or not points:
            raise ValueError(f"points: use names of {', '.join(POINT_NAMES)}, got {list(points)}")
        if not 0.0 <= lost_threshold <= 1.0:
            raise ValueError(f"lost_threshold must be in [0, 1], got {lost_threshold}")
        super().__init__(
            camera,
            [MARKER_SITES[p] for p in points],
            marker_sites=[MARKER_SITES[p] for p in POINT_NAMES],
            antialias=antialias,
            **options,
        )
        self.points = list(points)
        self._rows = [POINT_NAMES.index(p) for p in points]
        self.lost_threshold = float(lost_threshold)
        self.detector = ArucoMarkerDetector(marker_id, dictionary)

    def reset(self, model: mujoco.MjModel, data: mujoco.MjData) -> None:
        """Look up the sites, make the renderer, clear noise/delay/faults.

        Raises:
            ValueError: unknown camera or site.
        """
        self._start(model, renderer=True)
        self.detector.reset()

    def _measure(
        self, model: mujoco.MjModel, data: mujoco.MjData, frame: np.ndarray, truth: np.ndarray
    ) -> FeatureObservation:
        found = self.detector.detect(frame)
        if found.found and found.score >= self.lost_threshold:
            return _observation(found.points_px[self._rows], truth, found.score, "ok", frame)
        if found.found:
            why = f"marker score {found.score:.3f}, threshold {self.lost_threshold:g}"
        elif not _in_image(self._marker(model, data)[1:], self.width, self.height):
            why = "marker not detected: it is partly or wholly outside the image"
        else:
            why = found.reason or "marker not detected"
        held = self._last if self._last is not None else truth
        return self._not_measured(held.copy(), truth, found.score, frame, why, data.time)
