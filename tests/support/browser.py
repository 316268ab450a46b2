"""Shared set-up of the browser tests: Debian's Chromium, headless, SwiftShader WebGL (its
binary and flags are the benches', ``bench/chromium.py``)."""

from __future__ import annotations

import os

import pytest

from bench.chromium import CHROMIUM
from bench.chromium import CHROMIUM_FLAGS as CHROMIUM_FLAGS  # the browser tests' launch flags

BROWSER_MARKS = [
    pytest.mark.browser,
    pytest.mark.slow,
    # Outside CI a missing Chromium skips; in CI (CI=true) the test runs and fails loudly.
    pytest.mark.skipif(
        not CHROMIUM.exists() and not os.environ.get("CI"),
        reason="needs Debian chromium at /usr/bin/chromium (make test installs it as root)",
    ),
]

TAG_INPUT_JS = """(label) => {
  const l = [...document.querySelectorAll('label')].find(e => e.textContent.includes(label));
  if (!l) return false;
  let el = document.getElementById(l.htmlFor);
  if (!el || el.tagName !== 'INPUT') {
    const row = l.parentElement.parentElement.parentElement;
    el = row.querySelector('input:not([type=hidden])');
  }
  if (!el) return false;
  el.setAttribute('data-field', label);
  return true;
}"""
"""Marks the box of a viser input by its label (a text input has no id; a slider's box sits
beside it) with ``data-field``."""


def input_box(page: object, label: str) -> object:
    """A playwright locator of the box of the viser input labelled ``label``."""
    assert page.evaluate(TAG_INPUT_JS, label), f"no input labelled {label!r}"  # type: ignore[attr-defined]
    return page.locator(f'input[data-field="{label}"]').first  # type: ignore[attr-defined]
