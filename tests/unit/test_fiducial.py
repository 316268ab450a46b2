"""Tests for the ArUco fiducial: detection in rendered hand images against the projection."""

from pathlib import Path

import cv2
import numpy as np
import pytest

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)

# isort: split
import mujoco

from server.sim.fiducial import (
    MARKER_ID,
    POINT_NAMES,
    ArucoMarkerDetector,
    diagonal_intersection,
    project_marker_points,
    refine_corners,
)
from server.sim.render import HandCameraRenderer

SCENE = Path(__file__).resolve().parents[2] / "models" / "pa10" / "scene.xml"
W, H = 320, 240
FACE_M = 0.007  # the marker's face lies this far in front of the target body [m]

DISTANCES_M = (0.35, 0.6, 1.0, 1.4)
ROLLS_DEG = (0.0, 30.0, 90.0, 180.0, 250.0)


@pytest.fixture(scope="module")
def model() -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_path(str(SCENE))


def _pose(
    model: mujoco.MjModel, distance_m: float, roll_deg: float, w1_deg: float = 0.0
) -> mujoco.MjData:
    """Home posture, W2 rolled by ``roll_deg``, the marker ``distance_m`` ahead of the camera."""
    data = mujoco.MjData(model)
    mujoco.mj_resetDataKeyframe(model, data, model.key("home").id)
    mujoco.mj_forward(model, data)
    camera = data.cam_xpos[model.camera("hand_camera").id].copy()
    data.qpos[6] = np.radians(roll_deg)
    data.qpos[5] += np.radians(w1_deg)
    data.mocap_pos[0] = camera + np.array([distance_m + FACE_M, 0.0, 0.0])
    mujoco.mj_forward(model, data)
    return data


@pytest.mark.parametrize(("msaa", "rms_limit_px"), [(False, 0.5), (True, 0.2)])
def test_detection_matches_projection_at_distances_and_rolls(
    model: mujoco.MjModel, msaa: bool, rms_limit_px: float
) -> None:
    detector = ArucoMarkerDetector()
    errors = []
    with HandCameraRenderer(model, "hand_camera", W, H, msaa=msaa) as renderer:
        for distance in DISTANCES_M:
            for roll in ROLLS_DEG:
                for w1 in (0.0, 8.0):  # facing the marker, and seen at an angle off-centre
                    data = _pose(model, distance, roll, w1)
                    truth = project_marker_points(model, data, "hand_camera", W, H)
                    found = detector.detect(renderer.render(data))
                    assert found.found, (distance, roll, w1, found.reason)
                    assert found.score > 0.9
                    err = np.linalg.norm(found.points_px - truth, axis=1)
                    # c0 stays the marker's own corner whatever the roll (90°, 180° too)
                    assert err.max() < 1.0, (distance, roll, w1, err)
                    errors.append(err)
    rms = np.sqrt(np.mean(np.square(errors), axis=0))
    assert rms.max() < rms_limit_px, dict(zip(POINT_NAMES, rms.round(3), strict=True))


def test_marker_side_shrinks_with_distance(model: mujoco.MjModel) -> None:
    detector = ArucoMarkerDetector()
    with HandCameraRenderer(model, "hand_camera", W, H, msaa=True) as r:
        sides = [detector.detect(r.render(_pose(model, d, 0.0))).side_px for d in DISTANCES_M]
    # pinhole: side = f · 0.12 m / distance, f = 289.7 px
    f_px = 0.5 * H / np.tan(np.radians(22.5))
    np.testing.assert_allclose(sides, [0.12 * f_px / d for d in DISTANCES_M], atol=0.5)


def test_centre_is_the_diagonals_crossing_under_perspective(model: mujoco.MjModel) -> None:
    data = _pose(model, 0.5, 20.0, w1_deg=12.0)
    pts = project_marker_points(model, data, "hand_camera", W, H)
    np.testing.assert_allclose(diagonal_intersection(pts[1:]), pts[0], atol=1e-6)
    assert np.linalg.norm(pts[1:].mean(axis=0) - pts[0]) > 0.05  # the mean is not the centre


def test_not_found_out_of_view_or_partly_visible(model: mujoco.MjModel) -> None:
    detector = ArucoMarkerDetector()
    with HandCameraRenderer(model, "hand_camera", W, H) as r:
        for w1 in (30.0, 19.0):  # marker far out of view; marker cut by the image border
            data = _pose(model, 0.6, 0.0, w1_deg=w1)
            truth = project_marker_points(model, data, "hand_camera", W, H)
            outside = (truth[1:, 1] < -0.5) | (truth[1:, 1] > H - 0.5)
            assert outside.any(), truth
            found = detector.detect(r.render(data))
            assert not found.found
            assert found.reason == f"marker {MARKER_ID} not detected"
            assert np.isnan(found.points_px).all() and found.score == 0.0


def test_score_drops_with_blur_but_not_with_dimmer_light(model: mujoco.MjModel) -> None:
    detector = ArucoMarkerDetector()
    with HandCameraRenderer(model, "hand_camera", W, H) as r:
        image = r.render(_pose(model, 1.0, 0.0))
    sharp = detector.detect(image)
    dim = detector.detect((image * 0.5).astype(np.uint8))
    blurred = detector.detect(cv2.GaussianBlur(image, (0, 0), 1.5))
    assert sharp.found and dim.found and blurred.found
    assert dim.score > 0.95
    assert blurred.score < sharp.score - 0.05
    np.testing.assert_allclose(dim.points_px, sharp.points_px, atol=0.3)


def test_refine_corners_on_an_antialiased_square() -> None:
    true = np.array([[50.3, 30.7], [101.9, 38.2], [95.1, 90.6], [43.6, 83.4]])
    # Area-sampled: draw 8x larger, then average each 8x8 block (pixel centres at integers).
    s = 8
    big = np.full((120 * s, 160 * s), 255, dtype=np.uint8)
    cv2.fillPoly(big, [np.round(((true + 0.5) * s - 0.5) * 16).astype(np.int32)], 0, shift=4)
    img = cv2.resize(big, (160, 120), interpolation=cv2.INTER_AREA)
    rough = np.round(true) + np.array([[0.4, -0.3], [-0.4, 0.4], [0.3, 0.3], [-0.3, -0.4]])
    np.testing.assert_allclose(refine_corners(img, rough), true, atol=0.15)
    with pytest.raises(ValueError, match="too few edge points"):
        refine_corners(np.full((120, 160), 128, dtype=np.uint8), true)


def test_projection_is_nan_behind_the_camera(model: mujoco.MjModel) -> None:
    data = _pose(model, 0.6, 0.0)
    data.mocap_pos[0] = [0.3, 0.0, 1.0744]  # behind the hand camera
    mujoco.mj_forward(model, data)
    assert np.isnan(project_marker_points(model, data, "hand_camera", W, H)).all()


def test_constructor_validation() -> None:
    with pytest.raises(ValueError, match="dictionary: unknown"):
        ArucoMarkerDetector(dictionary="DICT_NOPE")
    with pytest.raises(ValueError, match="dictionary: unknown"):
        ArucoMarkerDetector(dictionary="CORNER_REFINE_NONE")
    with pytest.raises(ValueError, match=r"marker_id: must be an integer in \[0, 50\)"):
        ArucoMarkerDetector(marker_id=50)
    with pytest.raises(ValueError, match="image must have shape"):
        ArucoMarkerDetector().detect(np.zeros((4, 4, 4), dtype=np.uint8))


def test_other_markers_are_ignored() -> None:
    dictionary = cv2.aruco.getPredefinedDictionary(cv2.aruco.DICT_4X4_50)
    img = np.full((240, 320), 255, dtype=np.uint8)
    img[60:120, 40:100] = cv2.aruco.generateImageMarker(dictionary, 3, 60)
    img[60:120, 200:260] = cv2.aruco.generateImageMarker(dictionary, MARKER_ID, 60)
    found = ArucoMarkerDetector().detect(img)
    assert found.found
    np.testing.assert_allclose(found.points_px[0], [229.5, 89.5], atol=0.3)
    assert not ArucoMarkerDetector(marker_id=7).detect(img).found
