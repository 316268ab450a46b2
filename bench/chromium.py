"""The headless Chromium of the benches and the browser tests: Debian's binary and its flags.

The benches import it as ``chromium`` (their own folder is on the path), the tests as
``bench.chromium`` (``tests/support/browser.py``): one definition of the browser both drive.
"""

from __future__ import annotations

from pathlib import Path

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
"""Flags measured to work on these machines: WebGL on SwiftShader."""
