"""Tests for the template tracker on synthetic images with known sub-pixel shifts."""

import dataclasses

import cv2
import numpy as np
import pytest

from server.sim.tracker import TemplateTracker, TrackResult, _peak_offset

H, W = 240, 320


def _pattern(seed: int = 0) -> np.ndarray:
    """Smooth random texture plus a dark disc, shape (H, W), float32 grey levels."""
    rng = np.random.default_rng(seed)
    img = cv2.GaussianBlur(rng.uniform(40, 220, (H, W)).astype(np.float32), (0, 0), 2.0)
    cv2.circle(img, (160, 120), 6, 10.0, -1, lineType=cv2.LINE_AA)
    return img


def _shift(img: np.ndarray, dx: float, dy: float) -> np.ndarray:
    m = np.array([[1.0, 0.0, dx], [0.0, 1.0, dy]], dtype=np.float32)
    out = cv2.warpAffine(
        img, m, (img.shape[1], img.shape[0]), flags=cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT
    )
    return np.clip(out, 0, 255).astype(np.uint8)


@pytest.mark.parametrize("rgb", [False, True])
def test_recovers_subpixel_shifts(rgb: bool) -> None:
    base = _pattern()
    rng = np.random.default_rng(1)
    first = _shift(base, 0.0, 0.0)
    for dx, dy in rng.uniform(-8.0, 8.0, (25, 2)):
        tracker = TemplateTracker()
        moved = _shift(base, dx, dy)
        if rgb:
            tracker.init(np.dstack([first] * 3), np.array([160.0, 120.0]))
            res = tracker.update(np.dstack([moved] * 3))
        else:
            tracker.init(first, np.array([160.0, 120.0]))
            res = tracker.update(moved)
        assert not res.lost
        assert res.score > 0.95
        assert res.center_px.shape == (2,)
        np.testing.assert_allclose(res.center_px, [160.0 + dx, 120.0 + dy], atol=0.1)


def test_follows_a_sequence_and_subpixel_init() -> None:
    base = _pattern(2)
    tracker = TemplateTracker(template_size_px=24, search_margin_px=6)
    tracker.init(_shift(base, 0.3, -0.4), np.array([160.3, 119.6]))
    for k in range(1, 30):
        dx, dy = 0.3 + 0.7 * k, -0.4 + 0.45 * k
        res = tracker.update(_shift(base, dx, dy))
        assert not res.lost
        np.testing.assert_allclose(res.center_px, [160.0 + dx, 120.0 + dy], atol=0.1)


def test_window_clipped_at_border() -> None:
    base = _pattern(3)
    tracker = TemplateTracker()
    # Near the top-right corner the search window is cut to a few pixels of slack.
    tracker.init(_shift(base, 0.0, 0.0), np.array([W - 20.0, 18.0]))
    res = tracker.update(_shift(base, 0.6, -0.3))
    assert not res.lost
    np.testing.assert_allclose(res.center_px, [W - 20.0 + 0.6, 18.0 - 0.3], atol=0.1)


def test_lost_without_pattern_keeps_position() -> None:
    tracker = TemplateTracker()
    tracker.init(_shift(_pattern(), 0, 0), np.array([160.0, 120.0]))
    other = np.random.default_rng(9).uniform(0, 255, (H, W)).astype(np.uint8)
    for image in (other, np.full((H, W), 128, np.uint8)):
        res = tracker.update(image)
        assert res.lost
        assert res.score < 0.6
        np.testing.assert_allclose(res.center_px, [160.0, 120.0])


def test_lost_when_window_leaves_image() -> None:
    tracker = TemplateTracker()
    tracker.init(_shift(_pattern(), 0, 0), np.array([160.0, 120.0]))
    res = tracker.update(np.zeros((100, 100), np.uint8))  # the window is now outside
    assert res.lost
    assert res.score == 0.0


def test_threshold_controls_loss() -> None:
    base = _pattern()
    noisy = np.clip(
        _shift(base, 0, 0) + np.random.default_rng(4).normal(0, 40, (H, W)), 0, 255
    ).astype(np.uint8)
    lenient = TemplateTracker(lost_threshold=0.1)
    strict = TemplateTracker(lost_threshold=0.99)
    for tracker in (lenient, strict):
        tracker.init(_shift(base, 0, 0), np.array([160.0, 120.0]))
    assert not lenient.update(noisy).lost
    assert strict.update(noisy).lost


def test_peak_offset_exact_on_quadratic() -> None:
    yy, xx = np.mgrid[0:5, 0:5].astype(float)
    x0, y0 = 2.3, 1.8
    r = -(1.0 * (xx - x0) ** 2 + 0.4 * (xx - x0) * (yy - y0) + 2.0 * (yy - y0) ** 2)
    dx, dy = _peak_offset(r, 2, 2)
    assert (dx, dy) == pytest.approx((0.3, -0.2))


@pytest.mark.parametrize(
    ("kwargs", "name"),
    [
        ({"template_size_px": 2}, "template_size_px"),
        ({"template_size_px": 8.5}, "template_size_px"),
        ({"search_margin_px": 0}, "search_margin_px"),
        ({"lost_threshold": 1.5}, "lost_threshold"),
        ({"lost_threshold": -1.0}, "lost_threshold"),
    ],
)
def test_argument_validation(kwargs: dict[str, float], name: str) -> None:
    with pytest.raises(ValueError, match=name):
        TemplateTracker(**kwargs)  # type: ignore[arg-type]


def test_usage_errors() -> None:
    tracker = TemplateTracker()
    with pytest.raises(RuntimeError, match="init"):
        tracker.update(np.zeros((H, W), np.uint8))
    with pytest.raises(ValueError, match="center_px"):
        tracker.init(np.zeros((H, W), np.uint8), np.array([5.0, 120.0]))
    with pytest.raises(ValueError, match="shape"):
        tracker.init(np.zeros((H, W, 4), np.uint8), np.array([160.0, 120.0]))
    tracker.init(_shift(_pattern(), 0, 0), np.array([160.0, 120.0]))
    with pytest.raises(ValueError, match="shape"):
        tracker.update(np.zeros((H, W, 2), np.uint8))


def test_result_is_frozen() -> None:
    res = TrackResult(center_px=np.zeros(2), score=1.0, lost=False)
    with pytest.raises(dataclasses.FrozenInstanceError):
        res.score = 0.0  # type: ignore[misc]
