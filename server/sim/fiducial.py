"""ArUco fiducial: detect the target marker's centre and four corners [px] in the hand image.

OpenCV's ``cv2.aruco`` finds and decodes the marker (rotation- and
scale-robust); each side of the found quadrilateral is then located to a
fraction of a pixel by fitting a line to the points where the image crosses
half-way between the black border and the white board, and the corners are
the intersections of adjacent lines. The centre is the intersection of the
diagonals: a perspective camera maps the centre of a square there, so it is
exact for the pinhole model (the mean of the corners is not).

Point names, in the order of every ``(5, 2)`` array of this module:
``center`` and ``c0 … c3``, the marker's outer corners in ArUco's order
(``c0`` top left of the marker image, then clockwise). In the scene they are
the sites `MARKER_SITES`, whose projection is the ground truth.
"""

from __future__ import annotations

import contextlib
from dataclasses import dataclass

import cv2
import mujoco
import numpy as np

from server.sim.camera import camera_id, project_point, site_id
from server.sim.config import MARKER_POINTS

__all__ = [
    "MARKER_DICTIONARY",
    "MARKER_ID",
    "MARKER_SITES",
    "POINT_NAMES",
    "ArucoMarkerDetector",
    "MarkerDetection",
    "marker_site_ids",
    "project_marker_points",
]

MARKER_DICTIONARY = "DICT_4X4_50"
"""The OpenCV ArUco dictionary of the target marker (4 x 4 bits, one-cell border)."""

MARKER_ID = 14
"""The target marker's id in `MARKER_DICTIONARY` (models/pa10/assets/make_marker.py)."""

POINT_NAMES: tuple[str, ...] = MARKER_POINTS
"""The marker's points, in the row order of every (5, 2) point array."""

MARKER_SITES: dict[str, str] = {
    "center": "target_marker",
    "c0": "marker_c0",
    "c1": "marker_c1",
    "c2": "marker_c2",
    "c3": "marker_c3",
}
"""Point name → the scene site at that point of the marker (models/pa10/scene.xml)."""

_CELLS = 6
"""Cells across the marker image: 4 data bits and a one-cell border on each side."""


@dataclass(frozen=True)
class MarkerDetection:
    """The marker in one image.

    Attributes:
        points_px: shape (5, 2), ``(u, v)`` [px] of `POINT_NAMES` (u column,
            v row, pixel centres at integers); NaN when not found.
        found: whether the marker was detected and decoded.
        score: how well the image inside the found corners matches the
            marker's cells, unitless in [0, 1] (1 = every cell at its black or
            white level, 0 when not found).
        side_px: mean side of the marker in the image [px] (0 when not found).
        reason: why it was not found, or None.
    """

    points_px: np.ndarray
    found: bool
    score: float
    side_px: float
    reason: str | None = None


def _gray(image: np.ndarray) -> np.ndarray:
    """Shape (H, W) uint8 gray image from (H, W) or (H, W, 3) RGB."""
    img = np.asarray(image)
    if img.ndim == 3 and img.shape[2] == 3:
        return cv2.cvtColor(np.ascontiguousarray(img, dtype=np.uint8), cv2.COLOR_RGB2GRAY)
    if img.ndim == 2:
        return np.ascontiguousarray(img, dtype=np.uint8)
    raise ValueError(f"image must have shape (H, W) or (H, W, 3), got {img.shape}")


def _line_intersection(
    p1: np.ndarray, d1: np.ndarray, p2: np.ndarray, d2: np.ndarray
) -> np.ndarray:
    """Intersection of the lines ``p1 + s d1`` and ``p2 + t d2``, shape (2,)."""
    a = np.array([[d1[0], -d2[0]], [d1[1], -d2[1]]])
    s = np.linalg.solve(a, p2 - p1)
    return np.asarray(p1 + s[0] * d1)


def diagonal_intersection(corners_px: np.ndarray) -> np.ndarray:
    """Where the diagonals c0–c2 and c1–c3 of a quadrilateral cross, shape (2,) [px].

    Raises:
        numpy.linalg.LinAlgError: the diagonals are parallel (degenerate quad).
    """
    c = np.asarray(corners_px, dtype=float).reshape(4, 2)
    return _line_intersection(c[0], c[2] - c[0], c[1], c[3] - c[1])


def refine_corners(gray: np.ndarray, corners_px: np.ndarray, step_px: float = 0.25) -> np.ndarray:
    """Locate a dark square's sides to a fraction of a pixel and intersect them.

    Along each side (its middle 70 %, away from the corners) the image is
    sampled on short normals (bilinear, ``step_px`` apart) reaching a twelfth of
    the side in and out; on each normal the point where the profile crosses
    half-way between its inner (dark) and outer (bright) ends is found by
    linear interpolation; a line is fitted to those points (Huber loss) and
    adjacent lines are intersected.

    Args:
        gray: shape (H, W), the gray image.
        corners_px: shape (4, 2), the square's corners in order round it [px].
        step_px: sample spacing along each normal [px].

    Returns:
        Shape (4, 2), the refined corners [px], same order.

    Raises:
        ValueError: a side has too few edge points to fit (no contrast).
    """
    img = np.asarray(gray, dtype=np.float32)
    quad = np.asarray(corners_px, dtype=float).reshape(4, 2)
    centre = quad.mean(axis=0)
    lines: list[tuple[np.ndarray, np.ndarray]] = []
    for i in range(4):
        a, b = quad[i], quad[(i + 1) % 4]
        length = float(np.linalg.norm(b - a))
        if length < 4.0:
            raise ValueError(f"side {i} is {length:.3g} px long: too small to refine")
        t = (b - a) / length
        n = np.array([t[1], -t[0]])
        if np.dot(n, 0.5 * (a + b) - centre) < 0.0:
            n = -n  # outward
        reach = float(np.clip(length / 12.0, 1.5, 4.0))
        s = np.arange(-reach, reach + 1e-9, step_px)
        along = np.linspace(0.15, 0.85, max(8, int(0.7 * length)))
        base = a[None, :] + (along * length)[:, None] * t[None, :]
        xs = (base[:, None, 0] + s[None, :] * n[0]).astype(np.float32)
        ys = (base[:, None, 1] + s[None, :] * n[1]).astype(np.float32)
        prof = cv2.remap(img, xs, ys, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        lo, hi = prof[:, :3].mean(axis=1), prof[:, -3:].mean(axis=1)
        half = 0.5 * (lo + hi)
        above = prof >= half[:, None]
        cross = ~above[:, :-1] & above[:, 1:]
        ok = cross.any(axis=1) & (hi - lo > 20.0)
        if ok.sum() < 4:
            raise ValueError(f"side {i}: too few edge points ({int(ok.sum())})")
        rows = np.flatnonzero(ok)
        j = cross[rows].argmax(axis=1)
        p0, p1 = prof[rows, j], prof[rows, j + 1]
        offset = s[j] + (half[rows] - p0) / (p1 - p0) * step_px
        pts = (base[rows] + offset[:, None] * n[None, :]).astype(np.float32)
        vx, vy, x0, y0 = cv2.fitLine(pts, cv2.DIST_HUBER, 0, 0.01, 0.01).ravel()
        lines.append((np.array([x0, y0], dtype=float), np.array([vx, vy], dtype=float)))
    out = [_line_intersection(*lines[i - 1], *lines[i]) for i in range(4)]
    return np.array(out)


def _expected_cells(dictionary: cv2.aruco.Dictionary, marker_id: int) -> np.ndarray:
    """Shape (6, 6), 1 where the marker's cell is white, 0 where black."""
    bits = cv2.aruco.Dictionary.getBitsFromByteList(
        dictionary.bytesList[marker_id : marker_id + 1], dictionary.markerSize
    )
    cells = np.zeros((_CELLS, _CELLS))
    cells[1:-1, 1:-1] = bits
    return cells


def cell_score(gray: np.ndarray, corners_px: np.ndarray, expected: np.ndarray) -> float:
    """How well the image inside ``corners_px`` shows the expected cells, in [0, 1].

    The quadrilateral is warped to a 6 x 6-cell square; the centre half of
    each cell is averaged; levels are scaled so the expected black cells'
    mean is 0 and the white cells' is 1; the score is 1 minus the mean
    distance of the cells from their expected level (clipped to [0, 1]).
    Blur, a change of lighting or a wrong quadrilateral lower it.
    """
    cell_px = 8
    side = _CELLS * cell_px
    dst = np.array([[0, 0], [side, 0], [side, side], [0, side]], dtype=np.float32) - 0.5
    h = cv2.getPerspectiveTransform(np.asarray(corners_px, dtype=np.float32), dst)
    warped = cv2.warpPerspective(np.asarray(gray, dtype=np.float32), h, (side, side))
    q = cell_px // 4
    blocks = warped.reshape(_CELLS, cell_px, _CELLS, cell_px)[:, q:-q, :, q:-q]
    means = blocks.mean(axis=(1, 3))
    black, white = means[expected == 0].mean(), means[expected == 1].mean()
    if white - black <= 1.0:
        return 0.0
    level = (means - black) / (white - black)
    return float(np.clip(1.0 - np.abs(level - expected).mean(), 0.0, 1.0))


class ArucoMarkerDetector:
    """Find one ArUco marker and report its centre and corners with sub-pixel accuracy.

    Args:
        marker_id: the marker's id in the dictionary.
        dictionary: name of an OpenCV predefined dictionary (``cv2.aruco.DICT_*``).
        refine: refine the corners by edge-line fitting (`refine_corners`);
            False keeps ArUco's own (integer-contour) corners.

    Raises:
        ValueError: unknown dictionary, or an id outside it.
    """

    def __init__(
        self,
        marker_id: int = MARKER_ID,
        dictionary: str = MARKER_DICTIONARY,
        *,
        refine: bool = True,
    ) -> None:
        code = getattr(cv2.aruco, dictionary, None)
        if not dictionary.startswith("DICT_") or not isinstance(code, int):
            raise ValueError(f"dictionary: unknown ArUco dictionary {dictionary!r}")
        self._dictionary = cv2.aruco.getPredefinedDictionary(code)
        n = int(self._dictionary.bytesList.shape[0])
        if int(marker_id) != marker_id or not 0 <= marker_id < n:
            raise ValueError(f"marker_id: must be an integer in [0, {n}), got {marker_id}")
        self.marker_id = int(marker_id)
        self.dictionary = dictionary
        self.refine = refine
        params = cv2.aruco.DetectorParameters()
        params.cornerRefinementMethod = cv2.aruco.CORNER_REFINE_NONE
        self._detector = cv2.aruco.ArucoDetector(self._dictionary, params)
        self._expected = _expected_cells(self._dictionary, self.marker_id)
        self._last: np.ndarray | None = None

    def reset(self) -> None:
        """Forget the last position (used to pick among several copies of the marker)."""
        self._last = None

    def detect(self, image: np.ndarray) -> MarkerDetection:
        """Find the marker in one image.

        Args:
            image: shape (H, W) gray or (H, W, 3) RGB, uint8.

        Returns:
            The detection; ``found`` False (points NaN, a reason) when the
            marker is not in the image, only partly in it, or not decodable.

        Raises:
            ValueError: bad image shape.
        """
        gray = _gray(image)
        corners, ids, _ = self._detector.detectMarkers(gray)
        mine = (
            []
            if ids is None
            else [c for c, i in zip(corners, ids.ravel(), strict=True) if i == self.marker_id]
        )
        if not mine:
            return _not_found(f"marker {self.marker_id} not detected")
        quads = [np.asarray(c, dtype=float).reshape(4, 2) for c in mine]
        if self._last is not None and len(quads) > 1:
            last = self._last
            quads.sort(key=lambda q: float(np.linalg.norm(q.mean(axis=0) - last)))
        quad = quads[0]
        if self.refine:
            with contextlib.suppress(ValueError, np.linalg.LinAlgError):  # else ArUco's own
                quad = refine_corners(gray, quad)
        try:
            centre = diagonal_intersection(quad)
        except np.linalg.LinAlgError:
            return _not_found("degenerate marker outline")
        points = np.vstack([centre, quad])
        self._last = centre
        side = float(np.mean(np.linalg.norm(quad - np.roll(quad, -1, axis=0), axis=1)))
        score = cell_score(gray, quad, self._expected)
        return MarkerDetection(points, True, score, side)


def _not_found(reason: str) -> MarkerDetection:
    return MarkerDetection(np.full((len(POINT_NAMES), 2), np.nan), False, 0.0, 0.0, reason)


def marker_site_ids(model: mujoco.MjModel) -> np.ndarray:
    """Site ids of `POINT_NAMES`, shape (5,).

    Raises:
        ValueError: the model lacks one of `MARKER_SITES`.
    """
    return np.array([site_id(model, MARKER_SITES[name]) for name in POINT_NAMES])


def project_marker_points(
    model: mujoco.MjModel,
    data: mujoco.MjData,
    camera: str | int,
    width: int = 320,
    height: int = 240,
) -> np.ndarray:
    """Ground truth: the pinhole projection of the marker's points, shape (5, 2) [px].

    Rows follow `POINT_NAMES`; a point behind the camera is NaN. Forward
    kinematics must be current.

    Raises:
        ValueError: unknown camera, or the model lacks a marker site.
    """
    cam = camera_id(model, camera)
    out = np.full((len(POINT_NAMES), 2), np.nan)
    for row, sid in enumerate(marker_site_ids(model)):
        with contextlib.suppress(ValueError):  # behind the camera: stays NaN
            out[row] = project_point(model, data, cam, data.site_xpos[sid], width, height)
    return out
