"""Test configuration: pick the offscreen GL backend before anything imports mujoco."""

import os

import server  # noqa: F401  (server/__init__ selects MUJOCO_GL)

# Starlette's TestClient sends "Host: testserver"; the servers answer only the names in
# their Host allow-list (server/hosts.py), so the tests add that one name. Tests of the
# allow-list itself pass allowed_hosts explicitly.
os.environ.setdefault("PA10_SERVO_ALLOWED_HOSTS", '["testserver"]')
