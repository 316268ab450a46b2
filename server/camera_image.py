"""The one annotator of the hand image: tracked point, desired point, error, caption, legend.

Used by GET /api/runs/{id}/camera.png and by the live view's image panel (both show the
same picture). Points are clipped before OpenCV draws them (a far-off point from a
diverging run never overflows its int coordinates).
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from server.sim.types import Snapshot

__all__ = [
    "annotate",
    "camera_png",
    "caption",
    "desired_point_px",
    "feature_axes",
    "legend_items",
    "placeholder_image",
]

TRACKED_RGB = (40, 220, 60)
DESIRED_RGB = (235, 40, 40)
ERROR_RGB = (255, 215, 0)
OUTLINE_RGB = (0, 0, 0)
"""Edge drawn under every mark so that it shows on the white board as on the dark floor."""
TEXT_RGB = (235, 235, 235)
BAND_PX = 20
"""Height of the dark caption (top) and legend (bottom) bands [px]."""
BAND_ALPHA = 0.75
"""How much the bands darken the image (0 = not at all, 1 = black)."""
FONT = cv2.FONT_HERSHEY_SIMPLEX
FONT_SCALE = 0.45
LEGEND_SCALE = 0.38


def feature_axes(features: Sequence[str]) -> list[int]:
    """Image axes of the features: 0 for ``u``/``<point>.u`` (column), 1 for ``v`` (row)."""
    return [0 if f.rpartition(".")[2] == "u" else 1 for f in features]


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


LIMIT_PX = 30_000.0
"""Points are clipped to ±this before OpenCV, which draws with int coordinates [px]."""


def _pt(xy: np.ndarray) -> tuple[int, int]:
    u, v = np.clip(np.asarray(xy, dtype=float)[:2], -LIMIT_PX, LIMIT_PX)
    return round(float(u)), round(float(v))


def _band(img: np.ndarray, y0: int, y1: int, alpha: float = BAND_ALPHA) -> None:
    """Darken rows ``y0 … y1`` of ``img`` in place (a semi-opaque black band for text)."""
    rows = img[max(0, y0) : max(0, y1)]
    rows[:] = (rows.astype(np.float32) * (1.0 - alpha)).astype(np.uint8)


def _text(img: np.ndarray, text: str, org: tuple[int, int], scale: float = FONT_SCALE) -> None:
    """ASCII ``text`` in light grey on a band (cv2's Hershey fonts have no other glyphs)."""
    cv2.putText(img, text, org, FONT, scale, TEXT_RGB, 1, cv2.LINE_AA)


def _dashed_line(
    img: np.ndarray,
    a: tuple[int, int],
    b: tuple[int, int],
    rgb: tuple[int, int, int],
    *,
    on_px: int = 8,
    off_px: int = 6,
) -> None:
    """A 1 px dashed line from ``a`` to ``b``."""
    length = max(1.0, float(np.hypot(b[0] - a[0], b[1] - a[1])))
    period = on_px + off_px
    for k in range(int(length // period) + 1):
        t0, t1 = min(1.0, period * k / length), min(1.0, (period * k + on_px) / length)
        p0 = (round(a[0] + (b[0] - a[0]) * t0), round(a[1] + (b[1] - a[1]) * t0))
        p1 = (round(a[0] + (b[0] - a[0]) * t1), round(a[1] + (b[1] - a[1]) * t1))
        cv2.line(img, p0, p1, rgb, 1, cv2.LINE_AA)


def _cross(img: np.ndarray, xy: tuple[int, int], size: int) -> None:
    cv2.drawMarker(img, xy, OUTLINE_RGB, cv2.MARKER_CROSS, size, 4, cv2.LINE_AA)
    cv2.drawMarker(img, xy, TRACKED_RGB, cv2.MARKER_CROSS, size, 2, cv2.LINE_AA)


def _ring(img: np.ndarray, xy: tuple[int, int], r: int) -> None:
    cv2.circle(img, xy, r, OUTLINE_RGB, 4, cv2.LINE_AA)
    cv2.circle(img, xy, r, DESIRED_RGB, 2, cv2.LINE_AA)


def _error_line(img: np.ndarray, a: tuple[int, int], b: tuple[int, int]) -> None:
    cv2.line(img, a, b, OUTLINE_RGB, 6, cv2.LINE_AA)
    cv2.line(img, a, b, ERROR_RGB, 3, cv2.LINE_AA)


def caption(snap: Snapshot) -> str:
    """The image's caption, ASCII only: ``t = 3.2 s   e = -7.0 px`` (one value per feature)."""
    e = [
        f"{round(float(v), 1) + 0.0:+.1f}" if np.isfinite(v) else "lost"  # no "-0.0"
        for v in np.asarray(snap.e_px, dtype=float)
    ]
    err = e[0] if len(e) == 1 else "(" + ", ".join(e) + ")"
    return f"t = {snap.t_s:.1f} s   e = {err} px"


def legend_items(axes: Sequence[int]) -> list[str]:
    """The legend's entries (the symbols are drawn beside them): tracked, desired, error
    and, for one feature, the desired row (v) or column (u)."""
    items = ["tracked", "desired", "error"]
    if len(axes) == 1:
        items.append(f"desired {'v row' if axes[0] == 1 else 'u column'}")
    return items


def _legend(img: np.ndarray, axes: Sequence[int]) -> None:
    """The legend on a dark band along the bottom: each entry with its symbol drawn beside it."""
    h, w = img.shape[:2]
    _band(img, h - BAND_PX, h)
    y = h - BAND_PX // 2
    x = 6
    for item in legend_items(axes):
        if item == "tracked":
            _cross(img, (x + 6, y), 10)
        elif item == "desired":
            _ring(img, (x + 6, y), 4)
        elif item == "error":
            _error_line(img, (x + 1, y), (x + 12, y))
        else:
            _dashed_line(img, (x, y), (x + 13, y), DESIRED_RGB, on_px=4, off_px=3)
        x += 19
        (tw, th), _ = cv2.getTextSize(item, FONT, LEGEND_SCALE, 1)
        _text(img, item, (x, y + th // 2), LEGEND_SCALE)
        x += tw + 12
        if x >= w:
            break


def annotate(image: np.ndarray, snap: Snapshot, axes: Sequence[int]) -> np.ndarray:
    """Draw the tracked point, the desired point and the error on a copy of ``image``.

    Args:
        image: the hand image, (H, W, 3) uint8, row 0 on top.
        snap: the snapshot whose points to draw (``tracked_xy_px``, ``xd_px``, ``e_px``).
        axes: image axis of each feature (see `feature_axes`).

    Returns:
        The annotated (H, W, 3) uint8 image: green cross = tracked point, red
        circle = desired point, yellow line (black-edged) = error; with one
        feature a thin dashed red line marks the desired row (v) or column (u),
        where any point is on target. A dark band on top carries the caption
        (t [s], e [px]); one at the bottom the legend.
    """
    out = np.ascontiguousarray(image[:, :, :3], dtype=np.uint8).copy()
    h, w = out.shape[:2]
    tracked = np.asarray(snap.tracked_xy_px, dtype=float)
    finite = bool(np.all(np.isfinite(tracked)) and np.all(np.isfinite(snap.xd_px)))
    if finite:
        desired = desired_point_px(tracked, np.asarray(snap.xd_px), axes)
        if len(axes) == 1:
            d = _pt(desired)[axes[0]]
            a, b = ((0, d), (w - 1, d)) if axes[0] == 1 else ((d, 0), (d, h - 1))
            _dashed_line(out, a, b, DESIRED_RGB)
        _error_line(out, _pt(tracked), _pt(desired))
        _ring(out, _pt(desired), 7)
        _cross(out, _pt(tracked), 14)
    _band(out, 0, BAND_PX)
    _text(out, caption(snap), (6, BAND_PX - 6))
    _legend(out, axes)
    return out


def camera_png(snapshot: Snapshot, features: Sequence[str]) -> bytes:
    """The snapshot's hand image annotated (see `annotate`) as PNG bytes.

    Raises:
        ValueError: the snapshot has no image.
    """
    if snapshot.image is None:
        raise ValueError("the snapshot has no image")
    rgb = annotate(np.asarray(snapshot.image), snapshot, feature_axes(features))
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV fails only on invalid arrays
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
