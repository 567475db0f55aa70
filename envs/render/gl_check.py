"""Fail early and clearly when ``MUJOCO_GL`` names a backend whose system library is missing.

``import mujoco`` builds its GL context class from ``MUJOCO_GL`` at import time; with
``MUJOCO_GL=osmesa`` and no libOSMesa, MuJoCo 4.0.1 + PyOpenGL die inside that import with
``AttributeError: 'NoneType' object has no attribute 'glGetError'``. This module imports
neither MuJoCo nor PyOpenGL (only ``ctypes``, no subprocess), so ``envs`` can run it first.
"""

from __future__ import annotations

import ctypes
import os

from arm4dof.errors import GLBackendError

__all__ = ["APT_PACKAGES", "LIBRARIES", "GLBackendError", "check_requested_backend"]

#: Debian/Ubuntu packages each headless backend needs at run time.
APT_PACKAGES = {
    "egl": "libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri libgbm1",
    "osmesa": "libosmesa6",
}
#: Shared libraries whose presence means the backend can load (any one of each tuple).
LIBRARIES = {
    "egl": ("libEGL.so.1", "libEGL.so"),
    "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"),
}


def library_loads(backend: str) -> bool:
    """True if one of the backend's libraries can be loaded with ``ctypes``."""
    for name in LIBRARIES.get(backend, ()):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return backend not in LIBRARIES


def check_requested_backend() -> None:
    """Raise :class:`GLBackendError` if ``MUJOCO_GL`` is egl/osmesa and its library is missing.

    Does nothing when ``MUJOCO_GL`` is unset (the default order is tried lazily at the first
    render) or when MuJoCo is already imported (too late to matter).
    """
    backend = os.environ.get("MUJOCO_GL", "").strip().lower()
    if backend in LIBRARIES and not library_loads(backend):
        raise GLBackendError(
            f"MUJOCO_GL={backend} but none of {LIBRARIES[backend]} can be loaded; install them with "
            f"'apt-get install {APT_PACKAGES[backend]}', or unset MUJOCO_GL to let arm4dof choose.")
