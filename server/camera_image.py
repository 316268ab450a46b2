"""The one annotator of the hand image: every tracked point, its desired point, the error
between them, each point's name, a caption and a legend.

Used by GET /api/runs/{id}/camera.png, by the live view's image panel and by its replays
(all show the same picture). A run tracks one point (the template tracker: the marker
centre) or several (the ArUco tracker: the centre and corners its features name); each is
drawn with its own desired point and labelled with its name (`image_points`). Points are
clipped before OpenCV draws them (a far-off point from a diverging run never overflows its
int coordinates).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np

from server.sim.config import parse_feature
from server.sim.types import Snapshot

__all__ = [
    "ImagePoint",
    "annotate",
    "camera_png",
    "caption",
    "desired_point_px",
    "feature_axes",
    "image_points",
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
LABEL_SCALE = 0.36
"""Size of a point's name beside its marks."""
CAPTION_VALUES = 2
"""Most features whose error the caption lists one by one; more: their norm ‖e‖."""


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


@dataclass(frozen=True)
class ImagePoint:
    """One point drawn on the hand image.

    Attributes:
        name: the marker point (``center``, ``c0`` … ``c3``; ``""`` when unknown).
        tracked_px: its measured (u, v) [px] (NaN when lost).
        desired_px: its desired (u, v) [px]: the tracked point with each of its features
            set to x_d (a coordinate that is no feature stays the tracked one); None when
            unknown.
        axes: image axes of its features (0 = u, 1 = v).
    """

    name: str
    tracked_px: np.ndarray
    desired_px: np.ndarray | None
    axes: tuple[int, ...]


def image_points(snap: Snapshot) -> list[ImagePoint]:
    """Every tracked point of a snapshot with its desired point, in the order of ``points``.

    A snapshot that names its points (``points`` and ``tracked_points_px``) gives one entry
    per point; an older one (or a hand-made one) only its first point, ``tracked_xy_px``.
    """
    features = tuple(snap.features)
    xd = np.asarray(snap.xd_px, dtype=float).ravel()
    parsed: list[tuple[str, int]] = []
    for f in features:
        try:
            point, coordinate = parse_feature(f)
        except ValueError:
            point, coordinate = "", f
        parsed.append((point, 0 if coordinate == "u" else 1))
    tracked_all = snap.tracked_points_px
    names = tuple(snap.points)
    if tracked_all is None or not names or np.shape(tracked_all) != (len(names), 2):
        first = parsed[0][0] if parsed else ""
        names = (first,)
        tracked_all = np.asarray(snap.tracked_xy_px, dtype=float).reshape(1, 2)
    out: list[ImagePoint] = []
    for name, xy in zip(names, np.asarray(tracked_all, dtype=float), strict=True):
        tracked = np.array(xy, dtype=float)
        mine = [
            (axis, xd[k]) for k, (point, axis) in enumerate(parsed) if k < xd.size and point == name
        ]
        desired: np.ndarray | None = None
        if mine and len(xd) == len(features):
            desired = tracked.copy()
            for axis, value in mine:
                desired[axis] = value
        out.append(ImagePoint(name, tracked, desired, tuple(a for a, _ in mine)))
    return out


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
    """The image's caption, ASCII only: ``t = 3.2 s   e = -7.0 px`` (one value per feature;
    with more than `CAPTION_VALUES` features their norm: ``|e| = 12.3 px (6 features)``)."""
    values = np.asarray(snap.e_px, dtype=float).ravel()
    if values.size > CAPTION_VALUES:
        norm = f"{float(np.linalg.norm(values)):.1f}" if np.all(np.isfinite(values)) else "lost"
        return f"t = {snap.t_s:.1f} s   |e| = {norm} px ({values.size} features)"
    e = [
        f"{round(float(v), 1) + 0.0:+.1f}" if np.isfinite(v) else "lost"  # no "-0.0"
        for v in values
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


def _label(
    img: np.ndarray, text: str, xy: tuple[int, int], rgb: tuple[int, int, int], *, below: bool
) -> None:
    """A point's name beside ``xy``: above right (``below``: below right), kept inside the
    picture and off the bands."""
    h, w = img.shape[:2]
    (tw, th), _ = cv2.getTextSize(text, FONT, LABEL_SCALE, 1)
    x = min(max(xy[0] + 8, 1), max(1, w - tw - 1))
    y = xy[1] + 8 + th if below else xy[1] - 8
    y = min(max(y, BAND_PX + th + 1), h - BAND_PX - 2)
    cv2.putText(img, text, (x, y), FONT, LABEL_SCALE, OUTLINE_RGB, 3, cv2.LINE_AA)
    cv2.putText(img, text, (x, y), FONT, LABEL_SCALE, rgb, 1, cv2.LINE_AA)


LABEL_APART_PX = 12.0
"""A desired point this far from its tracked point gets a name of its own [px] (nearer,
the tracked point's name serves both)."""


def annotate(image: np.ndarray, snap: Snapshot, axes: Sequence[int]) -> np.ndarray:
    """Draw every tracked point, its desired point and the error on a copy of ``image``.

    Args:
        image: the hand image, (H, W, 3) uint8, row 0 on top.
        snap: the snapshot whose points to draw (see `image_points`; ``xd_px``, ``e_px``).
        axes: image axis of each feature (see `feature_axes`).

    Returns:
        The annotated (H, W, 3) uint8 image: per point a green cross = tracked,
        a red circle = desired, a yellow line (black-edged) = error, and the
        point's name (``center``, ``c0`` …) above right of the cross (green)
        and, when the ring is `LABEL_APART_PX` or more away, below right of the
        ring (red); with one feature a thin dashed red
        line marks the desired row (v) or column (u), where any point is on
        target. A dark band on top carries the caption (t [s], e [px]); one at
        the bottom the legend.
    """
    out = np.ascontiguousarray(image[:, :, :3], dtype=np.uint8).copy()
    h, w = out.shape[:2]
    points = image_points(snap)
    goal = points[0].desired_px if len(points) == 1 and len(axes) == 1 else None
    if goal is not None and np.all(np.isfinite(goal)):
        d = _pt(goal)[axes[0]]
        a, b = ((0, d), (w - 1, d)) if axes[0] == 1 else ((d, 0), (d, h - 1))
        _dashed_line(out, a, b, DESIRED_RGB)
    drawn = [p for p in points if np.all(np.isfinite(p.tracked_px))]
    for p in drawn:  # every error line first, so that no line hides another point's marks
        if p.desired_px is not None and np.all(np.isfinite(p.desired_px)):
            _error_line(out, _pt(p.tracked_px), _pt(p.desired_px))
    for p in drawn:
        if p.desired_px is not None and np.all(np.isfinite(p.desired_px)):
            _ring(out, _pt(p.desired_px), 7)
    for p in drawn:
        _cross(out, _pt(p.tracked_px), 14)
    for p in drawn:
        if not p.name:
            continue
        _label(out, p.name, _pt(p.tracked_px), TRACKED_RGB, below=False)
        goal = p.desired_px
        if goal is None or not np.all(np.isfinite(goal)):
            continue
        apart = float(np.hypot(*np.clip(goal - p.tracked_px, -LIMIT_PX, LIMIT_PX)))
        if apart >= LABEL_APART_PX:
            _label(out, p.name, _pt(goal), DESIRED_RGB, below=True)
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
