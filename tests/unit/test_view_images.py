"""The image panel: tracked point, desired point and error drawn on the hand image."""

from __future__ import annotations

import numpy as np

from server.view.images import (
    BAND_PX,
    DESIRED_RGB,
    ERROR_RGB,
    TRACKED_RGB,
    annotate,
    caption,
    desired_point_px,
    feature_axes,
    image_points,
    legend_items,
    placeholder_image,
)
from tests.support.snapshots import snap


def test_feature_axes() -> None:
    assert feature_axes(["v"]) == [1]
    assert feature_axes(["u", "v"]) == [0, 1]


def test_the_desired_point_is_the_tracked_point_with_the_features_set() -> None:
    tracked = np.array([160.0, 120.0])
    np.testing.assert_allclose(desired_point_px(tracked, np.array([100.0]), [1]), [160.0, 100.0])
    np.testing.assert_allclose(
        desired_point_px(tracked, np.array([10.0, 20.0]), [0, 1]), [10.0, 20.0]
    )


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
    assert near(out, (4, 80), DESIRED_RGB, r=2)  # the desired row (dashed), across the image
    assert not near(out, (60, 200), DESIRED_RGB)


def test_annotate_survives_a_lost_target() -> None:
    s = snap(tracked_xy_px=np.array([np.nan, np.nan]))
    out = annotate(np.zeros((240, 320, 3), dtype=np.uint8), s, [1])
    assert out.shape == (240, 320, 3)


def test_placeholder() -> None:
    img = placeholder_image(64, 48, "idle")
    assert img.shape == (48, 64, 3) and img.dtype == np.uint8


def test_on_the_white_board_the_caption_and_legend_sit_on_dark_bands() -> None:
    white = np.full((240, 320, 3), 255, dtype=np.uint8)
    s = snap(t_s=3.21, e_px=np.array([-7.04]), tracked_xy_px=np.array([160.0, 150.0]))
    out = annotate(white, s, [1]).astype(float)
    top, bottom = out[:BAND_PX], out[-BAND_PX:]
    for band in (top, bottom):
        assert np.median(band) < 100  # dark behind the text
        assert band.max() > 200  # light text on it
    assert np.median(out[BAND_PX:-BAND_PX]) == 255  # the picture itself is not darkened
    # the error line is edged in black: visible on white
    line = out[125:145, 150:170].reshape(-1, 3)
    assert np.any(np.all(np.abs(line - ERROR_RGB) < 40, axis=1))
    assert np.any(line.sum(axis=1) < 60)


def test_caption_and_legend_are_ascii() -> None:
    assert caption(snap(t_s=3.21, e_px=np.array([-7.04]))) == "t = 3.2 s   e = -7.0 px"
    two = snap(e_px=np.array([1.0, np.nan]))
    assert caption(two) == "t = 0.0 s   e = (+1.0, lost) px"
    assert caption(snap(e_px=np.array([-0.04]))) == "t = 0.0 s   e = +0.0 px"
    assert legend_items([1]) == ["tracked", "desired", "error", "desired v row"]
    assert legend_items([0, 1]) == ["tracked", "desired", "error"]
    for text in (caption(two), *legend_items([0])):
        assert text.isascii()


def test_marker_point_features_keep_their_axes() -> None:
    s = snap(features=("c0.u", "c0.v", "v"))
    assert s.feature_axes == [0, 1, 1]
    assert feature_axes(["c2.u", "u", "center.v"]) == [0, 0, 1]


def pose_snap(**changes: object):  # type: ignore[no-untyped-def]
    """A 6-feature snapshot: three marker corners tracked (as an arm7_pose cycle)."""
    tracked = np.array([[100.0, 80.0], [220.0, 90.0], [210.0, 180.0]])
    xd = np.array([110.0, 70.0, 230.0, 100.0, 200.0, 170.0])
    base: dict[str, object] = dict(
        features=("c0.u", "c0.v", "c1.u", "c1.v", "c2.u", "c2.v"),
        points=("c0", "c1", "c2"),
        tracked_points_px=tracked,
        truth_points_px=tracked.copy(),
        tracked_xy_px=tracked[0].copy(),
        x_px=tracked.ravel(),
        xd_px=xd,
        e_px=tracked.ravel() - xd,
        jhat=np.zeros((6, 7)),
        jtrue=np.zeros((6, 7)),
        active_joints=(1, 2, 3, 4, 5, 6, 7),
    )
    base.update(changes)
    return snap(**base)


def test_every_tracked_point_is_drawn_with_its_desired_point() -> None:
    s = pose_snap()
    points = image_points(s)
    assert [p.name for p in points] == ["c0", "c1", "c2"]
    np.testing.assert_allclose(points[1].tracked_px, [220.0, 90.0])
    np.testing.assert_allclose(points[1].desired_px, [230.0, 100.0])
    assert points[2].axes == (0, 1)
    out = annotate(np.full((240, 320, 3), 128, dtype=np.uint8), s, s.feature_axes)
    for p in points:
        assert near(out, tuple(int(v) for v in p.tracked_px), TRACKED_RGB, r=3)
        assert near(out, tuple(int(v) for v in p.desired_px), DESIRED_RGB, r=9)
    assert not near(out, (40, 200), DESIRED_RGB)  # no desired row/column across the image
    assert caption(s) == f"t = 0.0 s   |e| = {np.linalg.norm(s.e_px):.1f} px (6 features)"


def test_each_point_is_labelled_with_its_name() -> None:
    s = pose_snap()
    blank = annotate(np.full((240, 320, 3), 128, dtype=np.uint8), snap(), [1])
    out = annotate(np.full((240, 320, 3), 128, dtype=np.uint8), s, s.feature_axes)
    for p in image_points(s):  # the name above right of the cross, in its colour
        u, v = (int(c) for c in p.tracked_px)
        patch = out[v - 20 : v - 4, u + 6 : u + 30].reshape(-1, 3).astype(int)
        assert np.any(np.all(np.abs(patch - TRACKED_RGB) < 40, axis=1)), p.name
    assert not np.array_equal(blank, out)


def test_a_point_with_one_feature_keeps_its_other_coordinate() -> None:
    s = pose_snap(
        features=("center.v", "c0.u"),
        points=("center", "c0"),
        tracked_points_px=np.array([[160.0, 120.0], [100.0, 80.0]]),
        xd_px=np.array([100.0, 90.0]),
        x_px=np.array([120.0, 100.0]),
        e_px=np.array([20.0, 10.0]),
    )
    centre, c0 = image_points(s)
    np.testing.assert_allclose(centre.desired_px, [160.0, 100.0])
    np.testing.assert_allclose(c0.desired_px, [90.0, 80.0])
    assert centre.axes == (1,) and c0.axes == (0,)


def test_a_snapshot_without_named_points_draws_its_first_point() -> None:
    (only,) = image_points(snap())
    assert only.name == "center"
    np.testing.assert_allclose(only.desired_px, [160.0, 100.0])
    lost = pose_snap(tracked_points_px=np.full((3, 2), np.nan))
    out = annotate(np.zeros((240, 320, 3), dtype=np.uint8), lost, lost.feature_axes)
    assert out.shape == (240, 320, 3)
