"""The image panel: tracked point, desired point and error drawn on the hand image."""

from __future__ import annotations

import numpy as np

from server.view.images import (
    DESIRED_RGB,
    TRACKED_RGB,
    annotate,
    desired_point_px,
    feature_axes,
    infer_axes,
    placeholder_image,
)
from tests.test_view_plots import snap


def test_feature_axes() -> None:
    assert feature_axes(["v"]) == [1]
    assert feature_axes(["u", "v"]) == [0, 1]


def test_the_desired_point_is_the_tracked_point_with_the_features_set() -> None:
    tracked = np.array([160.0, 120.0])
    np.testing.assert_allclose(desired_point_px(tracked, np.array([100.0]), [1]), [160.0, 100.0])
    np.testing.assert_allclose(
        desired_point_px(tracked, np.array([10.0, 20.0]), [0, 1]), [10.0, 20.0]
    )


def test_axes_are_inferred_from_the_tracked_point() -> None:
    s = snap(x_px=np.array([120.0]), tracked_xy_px=np.array([160.0, 120.0]))
    assert infer_axes(s) == [1]
    s = snap(x_px=np.array([160.0]), tracked_xy_px=np.array([160.0, 120.0]))
    assert infer_axes(s) == [0]


def near(img: np.ndarray, xy: tuple[int, int], rgb: tuple[int, int, int], r: int = 8) -> bool:
    x, y = xy
    patch = img[max(0, y - r) : y + r + 1, max(0, x - r) : x + r + 1].reshape(-1, 3)
    return bool(np.any(np.all(np.abs(patch.astype(int) - rgb) < 40, axis=1)))


def test_annotate_draws_both_points_and_leaves_the_input_alone() -> None:
    image = np.full((240, 320, 3), 128, dtype=np.uint8)
    s = snap(
        tracked_xy_px=np.array([200.0, 150.0]),
        xd_px=np.array([80.0]),
        x_px=np.array([150.0]),
        e_px=np.array([70.0]),
    )
    out = annotate(image, s, [1])
    assert out.shape == image.shape and out.dtype == np.uint8
    assert np.all(image == 128)
    assert near(out, (200, 150), TRACKED_RGB)
    assert near(out, (200, 80), DESIRED_RGB)
    assert near(out, (10, 80), DESIRED_RGB, r=2)  # the desired row, across the image
    assert not near(out, (60, 200), DESIRED_RGB)


def test_annotate_survives_a_lost_target() -> None:
    s = snap(tracked_xy_px=np.array([np.nan, np.nan]))
    out = annotate(np.zeros((240, 320, 3), dtype=np.uint8), s, [1])
    assert out.shape == (240, 320, 3)


def test_placeholder() -> None:
    img = placeholder_image(64, 48, "idle")
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8
