"""Test configuration: the offscreen GL backend first; the group markers by directory.

Every test under ``tests/unit/`` is marked ``unit``, under ``tests/api/`` ``api`` and
under ``tests/e2e/`` ``e2e`` (``browser`` and ``slow`` are set by the tests themselves),
so that ``pytest -m unit`` or ``make test-unit`` runs one group alone.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

import server  # noqa: F401  (server/__init__ selects MUJOCO_GL)

# Starlette's TestClient sends "Host: testserver"; the servers answer only the names in
# their Host allow-list (server/hosts.py), so the tests add that one name. Tests of the
# allow-list itself pass allowed_hosts explicitly.
os.environ.setdefault("PA10_SERVO_ALLOWED_HOSTS", '["testserver"]')

TESTS = Path(__file__).resolve().parent
GROUPS = ("unit", "api", "e2e")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    for item in items:
        try:
            group = item.path.resolve().relative_to(TESTS).parts[0]
        except ValueError:
            continue
        if group in GROUPS:
            item.add_marker(getattr(pytest.mark, group))
