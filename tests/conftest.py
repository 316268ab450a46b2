"""Test configuration: the offscreen GL backend first; the group markers by directory.

Every test under ``tests/unit/`` is marked ``unit``, under ``tests/api/`` ``api`` and
under ``tests/e2e/`` ``e2e`` (``browser`` and ``slow`` are set by the tests themselves),
so that ``pytest -m unit`` or ``make test-unit`` runs one group alone.

Items that share a node id (schemathesis gives every fuzzed operation its test
function's id) get their own name as id: pytest-xdist's ``loadgroup`` schedules by id
and would otherwise run only the first of them.
"""

from __future__ import annotations

import os
from collections import Counter
from pathlib import Path

import pytest

import server  # noqa: F401  (server/__init__ selects MUJOCO_GL)

# Starlette's TestClient sends "Host: testserver"; the servers answer only the names in
# their Host allow-list (server/hosts.py), so the tests add that one name. Tests of the
# allow-list itself pass allowed_hosts explicitly.
os.environ.setdefault("PA10_SERVO_ALLOWED_HOSTS", '["testserver"]')

TESTS = Path(__file__).resolve().parent
GROUPS = ("unit", "api", "e2e")


def _set_nodeid(item: pytest.Item, nodeid: str) -> None:
    """Give ``item`` the id ``nodeid`` (pytest has no public way; its attribute changed in 9)."""
    if hasattr(item, "_id"):
        from _pytest.nodeid import coerce_node_id

        item._id = coerce_node_id(nodeid)
    else:
        item._nodeid = nodeid
    if item.nodeid != nodeid:
        raise pytest.UsageError(f"cannot give {item.name!r} its own node id (pytest changed?)")


def pytest_collection_modifyitems(items: list[pytest.Item]) -> None:
    ids = Counter(item.nodeid for item in items)
    for item in items:
        if ids[item.nodeid] > 1:
            _set_nodeid(item, f"{item.nodeid.rsplit('::', 1)[0]}::{item.name}")
        try:
            group = item.path.resolve().relative_to(TESTS).parts[0]
        except ValueError:
            continue
        if group in GROUPS:
            item.add_marker(getattr(pytest.mark, group))
    shared = [nodeid for nodeid, n in Counter(item.nodeid for item in items).items() if n > 1]
    if shared:
        raise pytest.UsageError(f"tests share node ids (xdist would skip some): {shared}")
