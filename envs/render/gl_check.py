"""Which system libraries each headless OpenGL backend needs, and a clear error when they are missing.

Nothing here runs at import: :func:`check_requested_backend` is called by
:func:`arm4dof.envs.render.gl_backend.select_backend` at the first render, so a
``MUJOCO_GL`` that names a backend whose library is missing fails only when pixels
are asked for. Simulation, logs without camera images and ``arm4dof model`` never
touch OpenGL.

With MuJoCo 4.1 and PyOpenGL 4.0, ``import mujoco`` under ``MUJOCO_GL=osmesa`` without
libOSMesa succeeds (MuJoCo imports its OSMesa context class, whose library functions
stay unresolved); creating a context is what fails. ``tests/test_gl_lazy.py`` checks
that in a subprocess with the library hidden. This module imports neither MuJoCo nor
PyOpenGL, only ``ctypes``.
"""

from __future__ import annotations

import ctypes
import os

from arm4dof.errors import GLBackendError

__all__ = ["APT_PACKAGES", "DEFAULT_ORDER", "LIBRARIES", "GLBackendError", "library_loads", "check_backend_name",
           "check_requested_backend", "backend_order", "install_hint"]

#: The headless backends tried in turn when ``MUJOCO_GL`` names none.
DEFAULT_ORDER = ("egl", "osmesa")

#: Debian/Ubuntu packages each headless backend needs at run time.
APT_PACKAGES = {
    "egl": "libegl1 libegl-mesa0 libopengl0 libgl1-mesa-dri libgbm1",
    "osmesa": "libosmesa6",
}
#: The values of ``MUJOCO_GL`` that MuJoCo's Python package accepts on Linux when it is imported (any other
#: value makes ``import mujoco`` itself fail); the blank value and the disabling ones included.
ACCEPTED_NAMES = ("", "egl", "osmesa", "glfw", "glx", "enable", "enabled", "on", "true", "1",
                  "disable", "disabled", "off", "false", "0")
#: Shared libraries whose presence means the backend can load (any one of each tuple).
LIBRARIES = {
    "egl": ("libEGL.so.1", "libEGL.so"),
    "osmesa": ("libOSMesa.so.8", "libOSMesa.so.6", "libOSMesa.so"),
}


def library_loads(backend: str) -> bool:
    """True if one of the backend's libraries can be loaded with ``ctypes`` (or it needs none listed)."""
    for name in LIBRARIES.get(backend, ()):
        try:
            ctypes.CDLL(name)
            return True
        except OSError:
            continue
    return backend not in LIBRARIES


def requested_backend() -> str:
    """The backend ``MUJOCO_GL`` names, lower-cased; ``""`` when it is unset or blank."""
    return os.environ.get("MUJOCO_GL", "").strip().lower()


def backend_order() -> tuple[str, ...]:
    """The backends tried, in turn: the one ``MUJOCO_GL`` names, else :data:`DEFAULT_ORDER`."""
    requested = requested_backend()
    return (requested,) if requested else DEFAULT_ORDER


def install_hint(order: tuple[str, ...]) -> str:
    """What to install for each backend of ``order``, for an error message."""
    return "; ".join(f"for {b}: apt-get install {APT_PACKAGES.get(b, '(see MuJoCo docs)')}" for b in order)


def check_backend_name() -> None:
    """Raise :class:`GLBackendError` if ``MUJOCO_GL`` holds a value MuJoCo refuses at import.

    Cheap (no library is loaded): the command line calls it before any command imports MuJoCo, so a
    misspelt backend gets one line naming the variable instead of a traceback from ``import mujoco``.
    """
    backend = requested_backend()
    if backend not in ACCEPTED_NAMES:
        raise GLBackendError(f"MUJOCO_GL={os.environ['MUJOCO_GL']!r} is not a backend MuJoCo knows; "
                             "use egl or osmesa (headless) or glfw, or unset it")


def check_requested_backend() -> None:
    """Raise :class:`GLBackendError` if ``MUJOCO_GL`` is egl or osmesa and its library cannot load.

    Does nothing when ``MUJOCO_GL`` is unset (the default order is tried at the first render)
    or names another backend. Loads the library with ``ctypes``, so call it only when
    something is about to render.
    """
    backend = requested_backend()
    if backend in LIBRARIES and not library_loads(backend):
        raise GLBackendError(
            f"MUJOCO_GL={backend} but none of {', '.join(LIBRARIES[backend])} can be loaded; install "
            f"them with 'apt-get install {APT_PACKAGES[backend]}', or unset MUJOCO_GL to let arm4dof choose")
