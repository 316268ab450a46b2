"""The hand-camera image of a snapshot with the tracked point, the desired point and the error."""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

from server.sim.run import Snapshot

__all__ = ["annotate", "camera_png", "desired_xy_px"]

_TRACKED = (40, 220, 40)  # RGB green
_DESIRED = (235, 60, 60)  # RGB red
_TRUTH = (60, 140, 255)  # RGB blue
_TEXT = (255, 255, 255)


def desired_xy_px(snapshot: Snapshot, features: Sequence[str]) -> np.ndarray:
    """The desired image point (u, v) [px], shape (2,).

    Axes that are features take x_d; the others keep the tracked coordinate
    (a single 'v' feature constrains the row only).
    """
    xy = np.array(snapshot.tracked_xy_px, dtype=np.float64)
    for value, axis in zip(snapshot.xd_px, features, strict=True):
        xy[0 if axis == "u" else 1] = float(value)
    return xy


_LIMIT_PX = 30_000.0  # OpenCV draws with int coordinates: keep far points representable


def _pt(xy: np.ndarray) -> tuple[int, int]:
    u, v = np.clip(xy[:2], -_LIMIT_PX, _LIMIT_PX)
    return round(float(u)), round(float(v))


def _finite(xy: np.ndarray) -> bool:
    return bool(np.all(np.isfinite(xy)))


def annotate(snapshot: Snapshot, features: Sequence[str]) -> np.ndarray:
    """Draw the tracked point, the desired point and the error onto the snapshot's image.

    Tracked (u, v): green cross in a circle; desired: red circle, with a red
    line along each free axis (a row for 'v' alone, a column for 'u' alone);
    error: a yellow arrow from tracked to desired; projection (ground truth):
    a small blue dot. The text gives t [s] and e [px].

    Args:
        snapshot: a snapshot whose ``image`` is an (H, W, 3) uint8 RGB array.
        features: the run's feature axes, e.g. ``["v"]``.

    Returns:
        A new (H, W, 3) uint8 RGB image.

    Raises:
        ValueError: the snapshot has no image.
    """
    if snapshot.image is None:
        raise ValueError("the snapshot has no image")
    img = np.ascontiguousarray(snapshot.image, dtype=np.uint8).copy()
    h, w = img.shape[:2]
    tracked = np.asarray(snapshot.tracked_xy_px, dtype=np.float64)
    desired = desired_xy_px(snapshot, features)
    if _finite(desired):
        if "u" not in features:
            cv2.line(img, (0, _pt(desired)[1]), (w - 1, _pt(desired)[1]), _DESIRED, 1)
        if "v" not in features:
            cv2.line(img, (_pt(desired)[0], 0), (_pt(desired)[0], h - 1), _DESIRED, 1)
        cv2.circle(img, _pt(desired), 7, _DESIRED, 2, cv2.LINE_AA)
    if _finite(tracked):
        cv2.drawMarker(img, _pt(tracked), _TRACKED, cv2.MARKER_CROSS, 14, 2)
        cv2.circle(img, _pt(tracked), 5, _TRACKED, 1, cv2.LINE_AA)
        if _finite(desired) and np.linalg.norm(desired - tracked) >= 2.0:
            cv2.arrowedLine(img, _pt(tracked), _pt(desired), (250, 220, 40), 1, cv2.LINE_AA)
    truth = np.asarray(snapshot.truth_xy_px, dtype=np.float64)
    if _finite(truth):
        cv2.circle(img, _pt(truth), 2, _TRUTH, -1)
    errors = ", ".join(f"{v:+.1f}" for v in np.asarray(snapshot.e_px, dtype=np.float64))
    label = f"t={snapshot.t_s:.2f} s  e=[{errors}] px"
    cv2.putText(img, label, (4, h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
    cv2.putText(img, label, (4, h - 6), cv2.FONT_HERSHEY_SIMPLEX, 0.4, _TEXT, 1, cv2.LINE_AA)
    return img


def camera_png(snapshot: Snapshot, features: Sequence[str]) -> bytes:
    """The annotated image (see :func:`annotate`) as PNG bytes."""
    rgb = annotate(snapshot, features)
    ok, buf = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:  # pragma: no cover - OpenCV fails only on invalid arrays
        raise RuntimeError("PNG encoding failed")
    return buf.tobytes()
