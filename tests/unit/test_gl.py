"""Tests for the MuJoCo GL backend selection."""

import ctypes.util
import os
import subprocess
import sys

import numpy as np
import pytest

import server  # noqa: F401  (selects MUJOCO_GL before mujoco loads)
from server.sim import gl


@pytest.fixture
def clean_env(monkeypatch: pytest.MonkeyPatch) -> pytest.MonkeyPatch:
    """No MUJOCO_GL / PYOPENGL_PLATFORM, and mujoco looks not yet imported."""
    monkeypatch.delenv("MUJOCO_GL", raising=False)
    monkeypatch.delenv("PYOPENGL_PLATFORM", raising=False)
    monkeypatch.delitem(sys.modules, "mujoco", raising=False)
    return monkeypatch


def test_import_server_sets_backend() -> None:
    assert os.environ.get("MUJOCO_GL", "") != ""


def test_user_value_is_kept(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setenv("MUJOCO_GL", "osmesa")
    clean_env.setattr(gl, "_egl_probe", lambda: True)
    assert gl.select_gl_backend() == "osmesa"
    assert os.environ["MUJOCO_GL"] == "osmesa"


def test_egl_when_probe_succeeds(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setattr(ctypes.util, "find_library", lambda name: f"lib{name}.so.1")
    clean_env.setattr(gl, "_egl_probe", lambda: True)
    assert gl.select_gl_backend() == "egl"
    assert os.environ["MUJOCO_GL"] == "egl"


def test_osmesa_when_probe_fails(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setattr(ctypes.util, "find_library", lambda name: f"lib{name}.so.1")
    clean_env.setattr(gl, "_egl_probe", lambda: False)
    assert gl.select_gl_backend() == "osmesa"
    assert os.environ["MUJOCO_GL"] == "osmesa"


def test_osmesa_without_libegl(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setattr(ctypes.util, "find_library", lambda name: None)
    assert gl._egl_probe() is False
    assert gl.select_gl_backend(probe=False) == "osmesa"


def test_follows_pyopengl_platform(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setenv("PYOPENGL_PLATFORM", "osmesa")
    clean_env.setattr(gl, "_egl_probe", lambda: True)
    assert gl.select_gl_backend() == "osmesa"


def test_warns_after_mujoco_import(clean_env: pytest.MonkeyPatch) -> None:
    clean_env.setitem(sys.modules, "mujoco", sys)
    with pytest.warns(RuntimeWarning, match="after mujoco"):
        gl.select_gl_backend()


def test_real_probe_returns_bool() -> None:
    assert isinstance(gl._egl_probe(), bool)


def test_fresh_interpreter_picks_and_renders() -> None:
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM")}
    code = (
        "import os, server, mujoco\n"
        'm = mujoco.MjModel.from_xml_string(\'<mujoco><worldbody><light pos="0 0 1"/>'
        '<geom size=".1"/></worldbody></mujoco>\')\n'
        "d = mujoco.MjData(m); mujoco.mj_forward(m, d)\n"
        "with mujoco.Renderer(m, 24, 32) as r:\n"
        "    r.update_scene(d); img = r.render()\n"
        "print(os.environ['MUJOCO_GL'], img.shape)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    backend, shape = out.stdout.strip().split(" ", 1)
    assert backend in ("egl", "osmesa")
    assert shape == "(24, 32, 3)"


@pytest.mark.skipif(os.environ.get("MUJOCO_GL") != "egl", reason="EGL backend not in use")
def test_probe_keeps_mujoco_egl_display_usable() -> None:
    import mujoco

    model = mujoco.MjModel.from_xml_string(
        '<mujoco><worldbody><light pos="0 0 1"/><geom size=".1"/></worldbody></mujoco>'
    )
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, 24, 32) as renderer:
        renderer.update_scene(data)
        before = renderer.render()
    assert gl._egl_probe() is True  # must leave MuJoCo's EGL display usable
    for _ in range(2):
        with mujoco.Renderer(model, 24, 32) as renderer:
            renderer.update_scene(data)
            np.testing.assert_array_equal(renderer.render(), before)
