"""The image panel: the hand image with the tracked point, the desired point and the error."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from server.sim.run import Snapshot

__all__ = ["annotate", "desired_point_px", "feature_axes", "placeholder_image"]

TRACKED_RGB = (40, 220, 60)
DESIRED_RGB = (235, 40, 40)
ERROR_RGB = (255, 200, 0)


def feature_axes(features: Sequence[str]) -> list[int]:
    """Image axes of the features: 0 for ``u`` (column), 1 for ``v`` (row)."""
    return [0 if f == "u" else 1 for f in features]


def infer_axes(snap: Snapshot) -> list[int]:
    """The feature axes of a snapshot whose config is unknown, from ``x_px`` vs the tracked point.

    ``x_px`` is the tracked (u, v) restricted to the features, so each feature
    equals one coordinate; ties (u = v) resolve to ``v``, the presets' feature.
    """
    axes: list[int] = []
    for i, x in enumerate(np.asarray(snap.x_px, dtype=float)):
        if len(snap.x_px) == 2:
            axes.append(i)
            continue
        u, v = snap.tracked_xy_px
        axes.append(0 if abs(x - u) < abs(x - v) else 1)
    return axes


def desired_point_px(
    tracked_xy_px: np.ndarray, xd_px: np.ndarray, axes: Sequence[int]
) -> np.ndarray:
    """The desired image point (u, v) [px]: the tracked point with each feature set to x_d.

    With one feature (say v) the other coordinate is free; it is drawn at the
    tracked point's value.
    """
    point = np.array(tracked_xy_px, dtype=float)
    for axis, value in zip(axes, xd_px, strict=True):
        point[axis] = value
    return point


def placeholder_image(
    width_px: int = 320, height_px: int = 240, text: str = "no run"
) -> np.ndarray:
    """A dark (H, W, 3) uint8 image with a centred caption, shown while there is no hand image."""
    img = np.full((height_px, width_px, 3), 30, dtype=np.uint8)
    size, _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, 0.6, 1)
    org = ((width_px - size[0]) // 2, (height_px + size[1]) // 2)
    cv2.putText(img, text, org, cv2.FONT_HERSHEY_SIMPLEX, 0.6, (200, 200, 200), 1, cv2.LINE_AA)
    return img


def _pt(xy: np.ndarray) -> tuple[int, int]:
    return (round(float(xy[0])), round(float(xy[1])))


def annotate(image: np.ndarray, snap: Snapshot, axes: Sequence[int]) -> np.ndarray:
    """Draw the tracked point, the desired point and the error on a copy of ``image``.

    Args:
        image: the hand image, (H, W, 3) uint8, row 0 on top.
        snap: the snapshot whose points to draw (``tracked_xy_px``, ``xd_px``, ``e_px``).
        axes: image axis of each feature (see `feature_axes`).

    Returns:
        The annotated (H, W, 3) uint8 image: green cross = tracked point, red
        circle = desired point (and, for one feature, a red line through the
        desired row/column), yellow line = error, caption = e [px] and t [s].
    """
    out = np.ascontiguousarray(image[:, :, :3], dtype=np.uint8).copy()
    h, w = out.shape[:2]
    tracked = np.asarray(snap.tracked_xy_px, dtype=float)
    finite = bool(np.all(np.isfinite(tracked)) and np.all(np.isfinite(snap.xd_px)))
    if finite:
        desired = desired_point_px(tracked, np.asarray(snap.xd_px), axes)
        if len(axes) == 1:
            d = round(float(desired[axes[0]]))
            a, b = ((0, d), (w - 1, d)) if axes[0] == 1 else ((d, 0), (d, h - 1))
            cv2.line(out, a, b, DESIRED_RGB, 1, cv2.LINE_AA)
        cv2.line(out, _pt(tracked), _pt(desired), ERROR_RGB, 2, cv2.LINE_AA)
        cv2.circle(out, _pt(desired), 7, DESIRED_RGB, 2, cv2.LINE_AA)
        cv2.drawMarker(out, _pt(tracked), TRACKED_RGB, cv2.MARKER_CROSS, 14, 2, cv2.LINE_AA)
    err = ", ".join(f"{e:+.1f}" for e in np.asarray(snap.e_px, dtype=float))
    caption = f"t = {snap.t_s:5.2f} s   e = [{err}] px"
    cv2.putText(out, caption, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(
        out, caption, (6, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (255, 255, 255), 1, cv2.LINE_AA
    )
    return out
