"""Template tracker: normalised cross-correlation in a search window with a sub-pixel peak."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["TemplateTracker", "TrackResult", "to_gray"]


@dataclass(frozen=True)
class TrackResult:
    """One tracking step.

    Attributes:
        center_px: shape (2,), ``(u, v)`` template centre [px] (u column, v
            row, pixel centres at integers); the last good position when lost.
        score: peak of the ``TM_CCOEFF_NORMED`` correlation, unitless in
            [-1, 1] (0.0 when no match could be made).
        lost: True when the score is below the threshold or the search window
            left the image.
    """

    center_px: np.ndarray
    score: float
    lost: bool


def to_gray(image: np.ndarray) -> np.ndarray:
    """Convert an image to single-channel float32.

    Args:
        image: shape (H, W) or (H, W, 3) RGB, any numeric dtype.

    Returns:
        Shape (H, W), float32 gray levels in the input's units.

    Raises:
        ValueError: for any other shape.
    """
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(img.astype(np.float32), cv2.COLOR_RGB2GRAY)
    if img.ndim == 2:
        return img.astype(np.float32)
    raise ValueError(f"image must have shape (H, W) or (H, W, 3), got {img.shape}")


def _peak_offset(r: np.ndarray, ix: int, iy: int) -> tuple[float, float]:
    """Sub-pixel offset of a correlation maximum by a 2-D quadratic fit.

    Fits ``f = f0 + g.d + d.H.d/2`` to the 3x3 neighbourhood of the integer
    maximum ``r[iy, ix]``; where that is not a proper maximum, or on a border,
    falls back to 1-D parabolas per axis (0 on a border axis).

    Args:
        r: shape (h, w), correlation map.
        ix: column of the integer maximum.
        iy: row of the integer maximum.

    Returns:
        ``(dx, dy)`` [px], each within [-0.5, 0.5].
    """
    h, w = r.shape
    c = float(r[iy, ix])
    inner_x = 0 < ix < w - 1
    inner_y = 0 < iy < h - 1
    gx = 0.5 * (r[iy, ix + 1] - r[iy, ix - 1]) if inner_x else 0.0
    hxx = r[iy, ix + 1] - 2.0 * c + r[iy, ix - 1] if inner_x else 0.0
    gy = 0.5 * (r[iy + 1, ix] - r[iy - 1, ix]) if inner_y else 0.0
    hyy = r[iy + 1, ix] - 2.0 * c + r[iy - 1, ix] if inner_y else 0.0
    if inner_x and inner_y:
        hxy = 0.25 * (r[iy + 1, ix + 1] - r[iy + 1, ix - 1] - r[iy - 1, ix + 1] + r[iy - 1, ix - 1])
        det = hxx * hyy - hxy * hxy
        if hxx < 0.0 and det > 0.0:
            dx = -(hyy * gx - hxy * gy) / det
            dy = -(hxx * gy - hxy * gx) / det
            if abs(dx) <= 1.0 and abs(dy) <= 1.0:
                return float(np.clip(dx, -0.5, 0.5)), float(np.clip(dy, -0.5, 0.5))
    dx = -gx / hxx if hxx < 0.0 else 0.0
    dy = -gy / hyy if hyy < 0.0 else 0.0
    return float(np.clip(dx, -0.5, 0.5)), float(np.clip(dy, -0.5, 0.5))


class TemplateTracker:
    """Track a square grayscale template by ``cv2.matchTemplate`` (``TM_CCOEFF_NORMED``).

    The template is fixed at `init`. Each `update` searches a window of
    ``template_size_px + 2 * search_margin_px`` pixels around the last
    position (clipped at the image borders), takes the correlation maximum
    and refines it by a quadratic fit. When lost, the position is kept, so
    the target can be re-acquired if it comes back into the window.

    Args:
        template_size_px: side of the square template [px], >= 3.
        search_margin_px: how far the target may move per update [px], >= 1.
        lost_threshold: minimum correlation score, unitless in (-1, 1].

    Raises:
        ValueError: on out-of-range arguments (the message names the parameter).
    """

    def __init__(
        self,
        template_size_px: int = 32,
        search_margin_px: int = 24,
        lost_threshold: float = 0.6,
    ) -> None:
        if int(template_size_px) != template_size_px or template_size_px < 3:
            raise ValueError(f"template_size_px must be an integer >= 3, got {template_size_px}")
        if int(search_margin_px) != search_margin_px or search_margin_px < 1:
            raise ValueError(f"search_margin_px must be an integer >= 1, got {search_margin_px}")
        if not -1.0 < lost_threshold <= 1.0:
            raise ValueError(f"lost_threshold must be in (-1, 1], got {lost_threshold}")
        self.template_size_px = int(template_size_px)
        self.search_margin_px = int(search_margin_px)
        self.lost_threshold = float(lost_threshold)
        self._template: np.ndarray | None = None
        self._center = np.zeros(2)

    @property
    def initialised(self) -> bool:
        """Whether `init` has been called."""
        return self._template is not None

    @property
    def center_px(self) -> np.ndarray:
        """Shape (2,), the current ``(u, v)`` estimate [px] (a copy)."""
        return self._center.copy()

    def init(self, image: np.ndarray, center_px: np.ndarray) -> None:
        """Grab the template centred on a (sub-pixel) point.

        Args:
            image: shape (H, W) or (H, W, 3) RGB.
            center_px: shape (2,), ``(u, v)`` of the template centre [px].

        Raises:
            ValueError: bad image shape, or the template would not fit inside
                the image at that point.
        """
        gray = to_gray(image)
        center = np.asarray(center_px, dtype=float).reshape(2)
        half = 0.5 * (self.template_size_px - 1)
        h, w = gray.shape
        if not (half <= center[0] <= w - 1 - half and half <= center[1] <= h - 1 - half):
            raise ValueError(
                f"center_px {center.tolist()} too close to the border of a {w}x{h} image "
                f"for a {self.template_size_px}-px template"
            )
        size = (self.template_size_px, self.template_size_px)
        self._template = cv2.getRectSubPix(gray, size, (float(center[0]), float(center[1])))
        self._center = center

    def update(self, image: np.ndarray) -> TrackResult:
        """Find the template near its last position.

        Args:
            image: shape (H, W) or (H, W, 3) RGB, same size as at `init`.

        Returns:
            The new position, the correlation score and whether the track is lost.

        Raises:
            RuntimeError: before `init`.
            ValueError: bad image shape.
        """
        if self._template is None:
            raise RuntimeError("TemplateTracker.update called before init()")
        img = np.asarray(image)
        if not (img.ndim == 2 or (img.ndim == 3 and img.shape[2] == 3)):
            raise ValueError(f"image must have shape (H, W) or (H, W, 3), got {img.shape}")
        h, w = img.shape[:2]
        t = self.template_size_px
        half = 0.5 * (t - 1)
        x0 = round(self._center[0] - half) - self.search_margin_px
        y0 = round(self._center[1] - half) - self.search_margin_px
        x1 = x0 + t + 2 * self.search_margin_px
        y1 = y0 + t + 2 * self.search_margin_px
        x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, w), min(y1, h)
        if x1 - x0 < t or y1 - y0 < t:
            return TrackResult(center_px=self._center.copy(), score=0.0, lost=True)
        window = to_gray(img[y0:y1, x0:x1])
        r = cv2.matchTemplate(window, self._template, cv2.TM_CCOEFF_NORMED)
        _, score, _, (ix, iy) = cv2.minMaxLoc(r)
        if not np.isfinite(score) or score < self.lost_threshold:
            return TrackResult(center_px=self._center.copy(), score=float(score), lost=True)
        dx, dy = _peak_offset(r, ix, iy)
        self._center = np.array([x0 + ix + dx + half, y0 + iy + dy + half])
        return TrackResult(center_px=self._center.copy(), score=float(score), lost=False)
