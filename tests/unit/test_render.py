"""Tests for the hand-camera renderer: image layout agrees with the pinhole projection."""

import numpy as np
import pytest

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)

# isort: split
import mujoco

from server.sim.camera import project_point
from server.sim.render import HandCameraRenderer
from tests.support.inline_scene import SCENE_XML


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(SCENE_XML)


def _dark_centroid(image: np.ndarray) -> np.ndarray:
    """Centroid (u, v) [px] of the pixels darker than mid-grey."""
    vs, us = np.nonzero(image.mean(axis=2) < 128)
    assert us.size > 20, "marker not visible"
    return np.array([us.mean(), vs.mean()])


@pytest.mark.parametrize(("width", "height"), [(320, 240), (160, 120)])
@pytest.mark.parametrize("q", [[0.0, 0.0], [0.1, -0.05], [-0.12, 0.08], [0.05, 0.15]])
def test_marker_centroid_matches_projection(
    model: mujoco.MjModel, q: list[float], width: int, height: int
) -> None:
    data = mujoco.MjData(model)
    data.qpos[:] = q
    mujoco.mj_forward(model, data)
    with HandCameraRenderer(model, "hand", width, height) as renderer:
        image = renderer.render(data)
    assert image.shape == (height, width, 3)
    assert image.dtype == np.uint8
    uv = project_point(model, data, "hand", data.site("target").xpos, width, height)
    np.testing.assert_allclose(_dark_centroid(image), uv, atol=1.0)


def test_shadows_off_and_model_untouched(model: mujoco.MjModel) -> None:
    samples = model.vis.quality.offsamples
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = HandCameraRenderer(model, "hand")
    assert model.vis.quality.offsamples == samples
    renderer.render(data)
    assert renderer._renderer is not None
    flags = renderer._renderer.scene.flags
    assert flags[mujoco.mjtRndFlag.mjRND_SHADOW] == 0
    assert flags[mujoco.mjtRndFlag.mjRND_REFLECTION] == 0
    renderer.close()


def test_close_is_idempotent_and_final(model: mujoco.MjModel) -> None:
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    renderer = HandCameraRenderer(model, "hand", 64, 48)
    renderer.close()
    renderer.close()
    with pytest.raises(RuntimeError, match="close"):
        renderer.render(data)


def test_argument_validation(model: mujoco.MjModel) -> None:
    with pytest.raises(ValueError, match="nope"):
        HandCameraRenderer(model, "nope")
    with pytest.raises(ValueError, match="width"):
        HandCameraRenderer(model, "hand", width=0)
    with pytest.raises(ValueError, match="height"):
        HandCameraRenderer(model, "hand", height=-3)
