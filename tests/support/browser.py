"""Shared set-up of the browser tests: Debian's Chromium, headless, SwiftShader WebGL."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

CHROMIUM = Path("/usr/bin/chromium")
"""Debian's Chromium (`make test` installs it as root); never a downloaded browser."""

CHROMIUM_FLAGS = [
    "--headless",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
]
"""Flags measured to work on these machines : WebGL on SwiftShader."""

BROWSER_MARKS = [
    pytest.mark.browser,
    pytest.mark.slow,
    # Outside CI a missing Chromium skips; in CI (CI=true) the test runs and fails loudly.
    pytest.mark.skipif(
        not CHROMIUM.exists() and not os.environ.get("CI"),
        reason="needs Debian chromium at /usr/bin/chromium (make test installs it as root)",
    ),
]
