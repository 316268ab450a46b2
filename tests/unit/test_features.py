"""Tests for the feature sources: projection (ground truth) and vision (render + track)."""

import dataclasses
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)

# isort: split
import mujoco

from server.sim.config import CameraFaults, Interval, LightChange
from server.sim.features import (
    ArucoSource,
    FeatureObservation,
    FeatureSource,
    ProjectionSource,
    VisionSource,
)
from server.sim.fiducial import MARKER_SITES, POINT_NAMES
from tests.support.inline_scene import SCENE_XML


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(SCENE_XML)


@pytest.fixture
def data(model: mujoco.MjModel) -> mujoco.MjData:
    d = mujoco.MjData(model)
    mujoco.mj_forward(model, d)
    return d


def _motion(n: int) -> Iterator[np.ndarray]:
    """Scripted joint motion at 30 Hz [rad], shape (2,) per step."""
    for k in range(n):
        t = k / 30.0
        yield np.array([0.08 * np.sin(1.3 * t), 0.06 * np.sin(0.9 * t + 0.5) - 0.03])


def _run(
    source: FeatureSource, model: mujoco.MjModel, data: mujoco.MjData, n: int
) -> list[FeatureObservation]:
    data.qpos[:] = next(_motion(1))
    mujoco.mj_forward(model, data)
    source.reset(model, data)
    out: list[FeatureObservation] = []
    for q in _motion(n):
        data.qpos[:] = q
        mujoco.mj_forward(model, data)
        out.append(source.observe(model, data))
    return out


def test_vision_tracks_marker_within_half_pixel(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    source = VisionSource("hand", "target")
    try:
        obs = _run(source, model, data, 150)
    finally:
        source.close()
    err = np.array([o.xy_px - o.truth_xy_px for o in obs])
    truth = np.array([o.truth_xy_px for o in obs])
    assert np.ptp(truth, axis=0).min() > 15.0  # the marker really moves in the image
    assert not any(o.lost for o in obs)
    assert min(o.score for o in obs) > 0.8
    assert np.sqrt((err**2).sum(axis=1).mean()) < 0.5
    image = obs[-1].image
    assert image is not None and image.shape == (240, 320, 3) and image.dtype == np.uint8


def test_vision_lost_when_marker_leaves_view(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    with_source = VisionSource("hand", "target", search_margin_px=8)
    try:
        with_source.reset(model, data)
        start = with_source.observe(model, data).xy_px
        data.qpos[:] = [0.5, 0.0]  # looks far away from the marker
        mujoco.mj_forward(model, data)
        obs = with_source.observe(model, data)
    finally:
        with_source.close()
    assert obs.lost
    np.testing.assert_allclose(obs.xy_px, start)


def test_projection_is_exact_and_fast_path_has_no_image(
    model: mujoco.MjModel, data: mujoco.MjData
) -> None:
    obs = _run(ProjectionSource("hand", "target"), model, data, 20)
    for o in obs:
        assert o.xy_px.shape == (2,) and o.truth_xy_px.shape == (2,)
        np.testing.assert_array_equal(o.xy_px, o.truth_xy_px)
        assert o.score == 1.0 and not o.lost and o.image is None
    with pytest.raises(dataclasses.FrozenInstanceError):
        obs[0].lost = True  # type: ignore[misc]


def test_projection_renders_only_when_asked(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    source = ProjectionSource("hand", "target", width=160, height=120, render_image=True)
    try:
        source.reset(model, data)
        obs = source.observe(model, data)
    finally:
        source.close()
    assert obs.image is not None and obs.image.shape == (120, 160, 3)


def test_projection_lost_outside_image(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    source = ProjectionSource("hand", "target")
    source.reset(model, data)
    data.qpos[:] = [0.5, 0.0]
    mujoco.mj_forward(model, data)
    obs = source.observe(model, data)
    assert obs.lost and obs.score == 0.0
    assert not 0.0 <= obs.truth_xy_px[0] < 320.0


def test_noise_statistics_and_seed(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    source = ProjectionSource("hand", "target", noise_px=0.7, seed=5)
    source.reset(model, data)
    first = np.array([source.observe(model, data).xy_px for _ in range(4000)])
    truth = source.observe(model, data).truth_xy_px
    err = first - truth
    np.testing.assert_allclose(err.std(axis=0), [0.7, 0.7], rtol=0.05)
    np.testing.assert_allclose(err.mean(axis=0), [0.0, 0.0], atol=0.05)
    assert abs(np.corrcoef(err.T)[0, 1]) < 0.05
    source.reset(model, data)  # the generator restarts from the seed
    again = np.array([source.observe(model, data).xy_px for _ in range(4000)])
    np.testing.assert_array_equal(first, again)
    other = ProjectionSource("hand", "target", noise_px=0.7, seed=6)
    other.reset(model, data)
    assert not np.array_equal(other.observe(model, data).xy_px, first[0])


@pytest.mark.parametrize("latency", [0, 1, 3])
def test_latency_delays_by_whole_cycles(
    model: mujoco.MjModel, data: mujoco.MjData, latency: int
) -> None:
    obs = _run(ProjectionSource("hand", "target", latency_frames=latency), model, data, 30)
    truth = np.array([o.truth_xy_px for o in obs])
    xy = np.array([o.xy_px for o in obs])
    assert np.abs(np.diff(truth, axis=0)).max() > 0.1  # consecutive truths differ
    for k in range(len(obs)):
        np.testing.assert_array_equal(xy[k], truth[max(k - latency, 0)])


def test_vision_latency_delays_image_too(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    source = VisionSource("hand", "target", latency_frames=2)
    try:
        obs = _run(source, model, data, 12)
    finally:
        source.close()
    for k in range(2, len(obs)):
        assert np.linalg.norm(obs[k].xy_px - obs[k - 2].truth_xy_px) < 0.5
    assert obs[0].image is obs[2].image


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"noise_px": -0.1}, "noise_px"),
        ({"latency_frames": -1}, "latency_frames"),
        ({"latency_frames": 1.5}, "latency_frames"),
        ({"width": 0}, "width"),
        ({"height": 0}, "height"),
    ],
)
def test_argument_validation(kwargs: dict[str, float], name: str) -> None:
    for cls in (ProjectionSource, VisionSource):
        with pytest.raises(ValueError, match=name):
            cls("hand", "target", **kwargs)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="search_margin_px"):
        VisionSource("hand", "target", search_margin_px=0)


def test_usage_errors(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    with pytest.raises(RuntimeError, match="reset"):
        ProjectionSource("hand", "target").observe(model, data)
    with pytest.raises(RuntimeError, match="reset"):
        VisionSource("hand", "target").observe(model, data)
    with pytest.raises(ValueError, match="nope"):
        ProjectionSource("hand", "nope").reset(model, data)
    with pytest.raises(ValueError, match="nope"):
        VisionSource("nope", "target").reset(model, data)


def test_vision_reset_after_close(model: mujoco.MjModel, data: mujoco.MjData) -> None:
    source = VisionSource("hand", "target")
    sources: list[FeatureSource] = [source, ProjectionSource("hand", "target")]
    for s in sources:
        s.reset(model, data)
    source.close()
    source.close()
    with pytest.raises(RuntimeError, match="close"):
        source.observe(model, data)
    source.reset(model, data)
    assert not source.observe(model, data).lost
    for s in sources:
        s.close()


# --- several points, the ArUco source and camera faults (the PA10 scene) --------------

PA10_SCENE = Path(__file__).resolve().parents[2] / "models" / "pa10" / "scene.xml"


@pytest.fixture(scope="module")
def pa10() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(PA10_SCENE))


def _home(model: mujoco.MjModel, roll_deg: float = 0.0) -> mujoco.MjData:
    d = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, d, model.key("home").id)
    d.qpos[6] = np.radians(roll_deg)
    mujoco.mj_forward(model, d)
    return d


@pytest.mark.parametrize("roll_deg", [0.0, 90.0, 180.0])
def test_aruco_source_reports_the_chosen_points(pa10: mujoco.MjModel, roll_deg: float) -> None:
    d = _home(pa10, roll_deg)
    source = ArucoSource("hand_camera", ["c2", "center", "c0"])
    try:
        source.reset(pa10, d)
        obs = source.observe(pa10, d)
    finally:
        source.close()
    assert obs.status == "ok" and obs.reason is None and obs.score > 0.9
    assert obs.points_px.shape == (3, 2)
    assert np.linalg.norm(obs.points_px - obs.truth_px, axis=1).max() < 0.5
    proj = ProjectionSource("hand_camera", [MARKER_SITES[p] for p in ("c2", "center", "c0")])
    proj.reset(pa10, d)
    np.testing.assert_allclose(proj.observe(pa10, d).points_px, obs.truth_px)


def test_aruco_source_lost_when_the_marker_leaves_the_image(pa10: mujoco.MjModel) -> None:
    d = _home(pa10)
    source = ArucoSource("hand_camera", ["center"])
    try:
        source.reset(pa10, d)
        good = source.observe(pa10, d)
        d.qpos[5] += np.radians(19.0)  # W1 tilts the camera: the marker's top is cut off
        mujoco.mj_forward(pa10, d)
        cut = source.observe(pa10, d)
    finally:
        source.close()
    assert cut.status == "lost" and cut.reason is not None and "outside the image" in cut.reason
    np.testing.assert_array_equal(cut.points_px, good.points_px)  # held at the last good value


def test_dropped_frames_are_seeded_and_at_the_configured_rate(pa10: mujoco.MjModel) -> None:
    d = _home(pa10)
    faults = CameraFaults(drop_probability=0.2)
    sites = [MARKER_SITES[p] for p in POINT_NAMES]
    source = ProjectionSource("hand_camera", sites, faults=faults, seed=3)
    source.reset(pa10, d)
    first = [source.observe(pa10, d).status for _ in range(2000)]
    assert set(first) == {"ok", "dropped"}
    assert first.count("dropped") / 2000 == pytest.approx(0.2, abs=0.03)
    source.reset(pa10, d)
    assert [source.observe(pa10, d).status for _ in range(2000)] == first
    noisy = ProjectionSource("hand_camera", sites, faults=faults, seed=3, noise_px=1.0)
    noisy.reset(pa10, d)  # noise draws do not change which frames drop
    assert [noisy.observe(pa10, d).status for _ in range(2000)] == first


@pytest.mark.parametrize("kind", ["projection", "template", "aruco"])
def test_occlusion_hides_the_marker_for_its_interval(pa10: mujoco.MjModel, kind: str) -> None:
    d = _home(pa10)
    faults = CameraFaults(occlusions=[Interval(t_start_s=0.1, t_end_s=0.2)])
    marker = [MARKER_SITES[p] for p in POINT_NAMES]
    source: ProjectionSource | VisionSource | ArucoSource
    if kind == "projection":
        source = ProjectionSource("hand_camera", "target_marker", faults=faults)
    elif kind == "template":
        source = VisionSource("hand_camera", "target_marker", faults=faults, marker_sites=marker)
    else:
        source = ArucoSource("hand_camera", ["center"], faults=faults)
    statuses = []
    try:
        source.reset(pa10, d)
        for t in (0.0, 0.1, 0.15, 0.2):
            d.time = t
            obs = source.observe(pa10, d)
            statuses.append(obs.status)
            if obs.status == "occluded" and obs.image is not None:
                u, v = np.round(obs.truth_px[0]).astype(int)
                assert (obs.image[v, u] == 90).all()  # the occluder covers the marker
    finally:
        source.close()
    assert statuses == ["ok", "occluded", "occluded", "ok"]


def test_light_change_and_blur_alter_the_image_the_tracker_sees(pa10: mujoco.MjModel) -> None:
    d = _home(pa10)
    faults = CameraFaults(light_changes=[LightChange(t_s=0.05, gain=0.4)], motion_blur=1.0)
    source = ArucoSource("hand_camera", ["center"], faults=faults)
    try:
        source.reset(pa10, d)
        bright = source.observe(pa10, d)
        d.time = 0.1
        dim = source.observe(pa10, d)
        d.qpos[5] += np.radians(1.5)  # ~8 px of image motion within the exposure
        mujoco.mj_forward(pa10, d)
        blurred = source.observe(pa10, d)
    finally:
        source.close()
    assert bright.image is not None and dim.image is not None and blurred.image is not None
    assert dim.image.max() <= 0.4 * 255 + 1 and bright.image.max() == 255
    assert dim.status == "ok"  # ArUco thresholds adaptively: dimmer light is no problem
    assert blurred.score < dim.score


def test_aruco_source_argument_validation() -> None:
    with pytest.raises(ValueError, match="points"):
        ArucoSource("hand_camera", ["c7"])
    with pytest.raises(ValueError, match="lost_threshold"):
        ArucoSource("hand_camera", lost_threshold=1.5)
