"""The browser tests' page set-up: a page of the view in Debian's Chromium, viser's inputs
found by their labels, screenshots of the 3-D canvas or of any box."""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from tests.support.browser import chromium

FIELD_JS = """(label) => {
  const l = [...document.querySelectorAll('label')].find(e => e.textContent.includes(label));
  if (!l) return null;
  let el = document.getElementById(l.htmlFor);
  if (!el || el.tagName !== 'INPUT') {
    // a text input has no id; a slider's box sits beside it: the row's visible input
    const row = l.parentElement.parentElement.parentElement;
    el = row.querySelector('input:not([type=hidden])');
  }
  if (!el) return null;
  el.setAttribute('data-field', label);
  return {id: l.htmlFor, value: el.value, disabled: el.disabled};
}"""
"""The box of a viser input by its label (for a slider: the number box beside it)."""


def field(page: Any, label: str) -> dict[str, Any]:
    """``{id, value, disabled}`` of the input labelled ``label`` (one round trip)."""
    found = page.evaluate(FIELD_JS, label)
    assert found is not None, f"no input labelled {label!r}"
    return dict(found)


def number_box(page: Any, label: str) -> Any:
    """A locator of the box of the text, number or slider input labelled ``label``."""
    field(page, label)
    return page.locator(f'input[data-field="{label}"]').first


def choose(page: Any, label: str, option_text: str) -> None:
    """Pick the option containing ``option_text`` of the dropdown labelled ``label``."""
    box = number_box(page, label)
    box.click(force=True)
    page.get_by_role("option").filter(has_text=option_text).first.click()


SCREENSHOT_DIR = Path(os.environ.get("PA10_SERVO_SCREENSHOT", tempfile.gettempdir()))
"""Where the browser tests leave their screenshots and measured numbers."""

CANVAS_JS = """() => {
  const rects = [...document.querySelectorAll('canvas')].map(c => c.getBoundingClientRect());
  const r = rects.reduce((a, b) => (b.width * b.height > a.width * a.height ? b : a));
  return {x: r.x, y: r.y, width: r.width, height: r.height};
}"""
"""The box of the largest canvas of the page: viser's 3-D view."""

PAGE_TIMEOUT_S = 90.0
"""Playwright's default timeout in these pages (screenshots too): a safety net that only a
hang reaches, not a speed test."""


def open_view(
    browser: Any,
    url: str,
    *,
    ready_text: str = "K gain [-]",
    viewport: tuple[int, int] = (1280, 800),
    timeout_s: float = PAGE_TIMEOUT_S,
) -> Any:
    """A new page of the view at ``url`` in ``browser``, once ``ready_text`` shows in it;
    ``timeout_s`` is playwright's default timeout in the page."""
    page = browser.new_page(viewport={"width": viewport[0], "height": viewport[1]})
    page.set_default_timeout(timeout_s * 1000.0)
    page.goto(url)
    page.get_by_text(ready_text).first.wait_for()
    return page


@contextlib.contextmanager
def chromium_page(
    url: str,
    *,
    ready_text: str = "K gain [-]",
    viewport: tuple[int, int] = (1280, 800),
    timeout_s: float = PAGE_TIMEOUT_S,
) -> Iterator[Any]:
    """A page of ``url`` in Debian's headless Chromium, once ``ready_text`` shows in it."""
    with chromium() as browser:
        yield open_view(browser, url, ready_text=ready_text, viewport=viewport, timeout_s=timeout_s)


def screenshot_grey(page: Any, box: dict[str, float] | None = None) -> np.ndarray:
    """Grey levels (H, W) float of a screenshot, cropped to ``box`` (default: the 3-D canvas)."""
    import cv2

    box = box if box is not None else page.evaluate(CANVAS_JS)
    img = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_GRAYSCALE)
    x, y, w, h = (int(box[k]) for k in ("x", "y", "width", "height"))
    return np.asarray(img[max(0, y) : y + h, max(0, x) : x + w], dtype=float)


def screenshot_rgb(page: Any, box: dict[str, float]) -> np.ndarray:
    """RGB (H, W, 3) uint8 of a screenshot cropped to ``box`` (page pixels)."""
    import cv2

    img = cv2.imdecode(np.frombuffer(page.screenshot(), np.uint8), cv2.IMREAD_COLOR)
    x, y, w, h = (int(box[k]) for k in ("x", "y", "width", "height"))
    return np.ascontiguousarray(img[max(0, y) : y + h, max(0, x) : x + w, ::-1])
