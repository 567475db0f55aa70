"""The process's OpenGL backend, chosen at the first render, and every GL context arm4dof makes.

MuJoCo's Python package reads ``MUJOCO_GL`` once, when ``mujoco`` is first imported, and
``mujoco.Renderer`` then uses that backend without a word. An environment imports ``mujoco``
long before anyone asks for pixels, so :func:`select_backend` makes the choice itself, in this
process and without subprocesses, when the first renderer is made:

1. ``MUJOCO_GL`` set: exactly that backend is used (no fallback); for egl or osmesa whose
   library cannot be loaded, :class:`~arm4dof.errors.GLBackendError` names the package.
2. Otherwise ``egl`` is tried, then ``osmesa``: MuJoCo's context class for it is imported
   (``PYOPENGL_PLATFORM`` set first, since PyOpenGL reads it once) and a real 1x1 context is
   made and freed. The first backend that works is kept for the life of the process.
3. None works: :class:`~arm4dof.errors.GLBackendError` names the Debian packages to install.

The context classes handed out have their ``__del__`` disabled: their owner frees them
explicitly, never a finaliser at interpreter exit (Gymnasium bug #455). Every context made
through :func:`new_context` is remembered, for :func:`gl_context_made`.
"""

from __future__ import annotations

import os
import sys
import warnings
from typing import Any

from arm4dof.envs.render.gl_check import (APT_PACKAGES, GLBackendError, backend_order, check_requested_backend,
                                          install_hint, library_loads, requested_backend)

__all__ = ["select_backend", "new_context", "gl_context_made"]

_chosen: tuple[str, type] | None = None
_context_made = False  # set by new_context: this process has created a GL context (its driver's threads run)


def new_context(cls: type, width: int, height: int) -> Any:
    """A GL context of class ``cls`` (from :func:`select_backend`) of ``width`` x ``height`` [px],
    recorded for :func:`gl_context_made`."""
    global _context_made
    _context_made = True
    return cls(width, height)


def gl_context_made() -> bool:
    """Whether this process has created a GL context (a probe's or a renderer's, even if freed since).
    Importing ``mujoco`` loads its GL modules but creates none; a context starts the driver's threads
    (llvmpipe's rasterizers), which a forked child does not inherit, so its first render would wait for
    them forever: a process for which this is true must spawn its workers, not fork them. It sees only the
    contexts made through this module, not another library's (``mujoco.Renderer``, Gymnasium's), so a
    false value does not prove that forking is safe: :class:`~arm4dof.experiments.paper_pool.PaperPool`
    forks only when its caller asks."""
    return _context_made


def _context_class(backend: str) -> type:
    """Import MuJoCo's GLContext for ``backend`` (PyOpenGL platform set beforehand)."""
    if backend in ("egl", "osmesa") and "OpenGL" not in sys.modules:
        os.environ["PYOPENGL_PLATFORM"] = backend
    if backend == "egl":
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    elif backend == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise GLBackendError(f"unsupported MUJOCO_GL={backend!r}; use egl, osmesa or glfw")
    # Freed explicitly by its owner (OffscreenRenderer.close()), never from a finaliser.
    return type(f"_Owned{GLContext.__name__}", (GLContext,), {"__del__": lambda self: None})


def _forget_pyopengl() -> None:
    """Drop a half-initialised PyOpenGL so the next backend can set its platform."""
    for name in [n for n in sys.modules if n == "OpenGL" or n.startswith(("OpenGL.", "mujoco.egl",
                                                                          "mujoco.osmesa"))]:
        del sys.modules[name]
    os.environ.pop("PYOPENGL_PLATFORM", None)


def _probe(backend: str) -> type:
    """Return the context class of ``backend`` after creating and freeing a 1x1 context."""
    if not library_loads(backend):
        raise OSError(f"its system library cannot be loaded (apt-get install {APT_PACKAGES[backend]})")
    cls = _context_class(backend)
    with warnings.catch_warnings(record=True) as said:  # GLFW reports its failures as warnings only
        warnings.simplefilter("always")
        ctx = new_context(cls, 1, 1)
    try:
        if backend == "glfw" and not getattr(ctx, "_context", True):
            why = str(said[0].message) if said else "no reason given"
            raise OSError(f"GLFW made no window ({why}): it needs a display; headless, set MUJOCO_GL=egl or "
                          "MUJOCO_GL=osmesa")
        ctx.make_current()
    finally:
        ctx.free()
    return cls


def select_backend() -> tuple[str, type]:
    """Choose the GL backend once per process (see the module docstring).

    Returns:
        ``(name, context_class)``.

    Raises:
        GLBackendError: If the requested backend, or every default one, fails.
    """
    global _chosen
    if _chosen is not None:
        return _chosen
    check_requested_backend()
    requested, order = requested_backend(), backend_order()
    errors = []
    for backend in order:
        try:
            cls = _probe(backend)
        except Exception as exc:  # noqa: BLE001 - any failure means "try the next one"
            errors.append(f"{backend}: {type(exc).__name__}: {exc}")
            if not requested:
                _forget_pyopengl()
            continue
        os.environ["MUJOCO_GL"] = backend
        _chosen = (backend, cls)
        return _chosen
    hint = install_hint(order)
    raise GLBackendError(f"no OpenGL backend works ({' | '.join(errors)}). Install the system "
                         f"libraries ({hint}) and the Python package PyOpenGL, or set MUJOCO_GL.")
