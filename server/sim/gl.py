"""Pick MuJoCo's offscreen OpenGL backend (EGL on Mesa, else OSMesa) before mujoco loads."""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import sys
import warnings

_EGL_PLATFORM_DEVICE_EXT = 0x313F
_EGL_NO_DISPLAY = None
_EGL_TRUE = 1
_MAX_DEVICES = 16


def _egl_probe() -> bool:
    """Tell whether EGL can initialise a headless display on some device.

    Loads ``libEGL`` with ctypes (no PyOpenGL, no mujoco), enumerates the EGL
    devices with ``eglQueryDevicesEXT`` (Mesa exposes llvmpipe as a software
    device) and initialises a display on the first one that works. The display
    is deliberately not terminated: EGL returns the same handle to MuJoCo,
    whose own ``eglInitialize`` is then a no-op, whereas ``eglTerminate`` would
    kill a display MuJoCo may already be rendering with. Takes ~20 ms warm.

    Returns:
        True when a device display initialises, False otherwise (library
        missing, no device extension, no device, or initialisation failure).
    """
    name = ctypes.util.find_library("EGL")
    if name is None:
        return False
    try:
        egl = ctypes.CDLL(name)
        get_proc = egl.eglGetProcAddress
        get_proc.restype = ctypes.c_void_p
        get_proc.argtypes = [ctypes.c_char_p]
        query_ptr = get_proc(b"eglQueryDevicesEXT")
        display_ptr = get_proc(b"eglGetPlatformDisplayEXT")
        if not query_ptr or not display_ptr:
            return False
        query_devices = ctypes.CFUNCTYPE(
            ctypes.c_uint,
            ctypes.c_int,
            ctypes.POINTER(ctypes.c_void_p),
            ctypes.POINTER(ctypes.c_int),
        )(query_ptr)
        get_display = ctypes.CFUNCTYPE(
            ctypes.c_void_p, ctypes.c_uint, ctypes.c_void_p, ctypes.c_void_p
        )(display_ptr)
        initialize = egl.eglInitialize
        initialize.restype = ctypes.c_uint
        initialize.argtypes = [
            ctypes.c_void_p,
            ctypes.POINTER(ctypes.c_int),
            ctypes.POINTER(ctypes.c_int),
        ]

        devices = (ctypes.c_void_p * _MAX_DEVICES)()
        count = ctypes.c_int(0)
        if query_devices(_MAX_DEVICES, devices, ctypes.byref(count)) != _EGL_TRUE:
            return False
        for i in range(count.value):
            display = get_display(_EGL_PLATFORM_DEVICE_EXT, devices[i], None)
            if display == _EGL_NO_DISPLAY:
                continue
            major, minor = ctypes.c_int(0), ctypes.c_int(0)
            if initialize(display, ctypes.byref(major), ctypes.byref(minor)) == _EGL_TRUE:
                return True
    except (OSError, AttributeError):
        return False
    return False


def select_gl_backend(probe: bool = True) -> str:
    """Choose MuJoCo's offscreen GL backend and export it as ``MUJOCO_GL``.

    A value the user already set (non-empty ``MUJOCO_GL``) is never changed.
    Otherwise: a non-empty ``PYOPENGL_PLATFORM`` of ``egl`` or ``osmesa`` is
    followed (MuJoCo refuses a conflicting pair); else ``egl`` when ``libEGL``
    is found and (if ``probe``) a headless EGL display initialises; else
    ``osmesa``. Must run before the first ``import mujoco``, which reads the
    variable once; when mujoco is already imported a warning is issued and no
    probe is made.

    Args:
        probe: initialise (and release) an EGL display to check that EGL works,
            rather than only checking that the library exists.

    Returns:
        The backend now in ``os.environ["MUJOCO_GL"]``, e.g. ``"egl"``.
    """
    current = os.environ.get("MUJOCO_GL", "").strip()
    if current:
        return current
    if "mujoco" in sys.modules:
        warnings.warn(
            "select_gl_backend() called after mujoco was imported: MUJOCO_GL has no effect now",
            RuntimeWarning,
            stacklevel=2,
        )
        probe = False
    platform = os.environ.get("PYOPENGL_PLATFORM", "").strip().lower()
    if platform in ("egl", "osmesa"):
        backend = platform
    elif ctypes.util.find_library("EGL") is not None and (not probe or _egl_probe()):
        backend = "egl"
    else:
        backend = "osmesa"
    os.environ["MUJOCO_GL"] = backend
    return backend
