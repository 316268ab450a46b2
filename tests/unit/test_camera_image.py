"""The one hand-image annotator: the REST camera.png and the live view draw the same picture,
and points far outside the image (a diverging run) are clipped, never an OpenCV error."""

from __future__ import annotations

import cv2
import numpy as np

from server.camera_image import LIMIT_PX, annotate, camera_png, feature_axes
from server.view import images
from tests.support.snapshots import snap


def _image() -> np.ndarray:
    return np.full((240, 320, 3), 90, dtype=np.uint8)


def test_the_rest_api_and_the_view_draw_the_same_picture() -> None:
    s = snap(1.0, image=_image())
    png = camera_png(s, ["v"])
    decoded = cv2.cvtColor(
        cv2.imdecode(np.frombuffer(png, np.uint8), cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB
    )
    view = images.annotate(_image(), s, feature_axes(["v"]))
    np.testing.assert_array_equal(decoded, view)
    assert images.annotate is annotate


def test_points_far_off_the_image_are_clipped() -> None:
    far = np.array([1e300, -1e300])
    s = snap(1.0, image=_image(), tracked_xy_px=far, xd_px=np.array([1e18]))
    out = annotate(_image(), s, [1])
    assert out.shape == (240, 320, 3)
    assert LIMIT_PX < 2**31
    assert camera_png(snap(image=_image(), tracked_xy_px=np.array([5e9, 5e9])), ["v"])
