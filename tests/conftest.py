"""Test configuration: pick the offscreen GL backend before anything imports mujoco."""

import server  # noqa: F401  (server/__init__ selects MUJOCO_GL)
