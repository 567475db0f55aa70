"""Offscreen RGB and depth images of a model, in a GL context this module owns and frees.

An :class:`OffscreenRenderer` takes its GL backend from
:func:`~arm4dof.envs.render.gl_backend.select_backend` when it is made (never at import), and
frees its MuJoCo and GL contexts in :meth:`~OffscreenRenderer.close` (idempotent), never from a
finaliser. It reads from whatever ``MjData`` it is handed at each call, so a reset of the
simulation never leaves it pointing at stale buffers (black frames, Gymnasium #1002).

A :class:`RendererPool` keeps renderers open for reuse and closes them itself; the cameras of one
model drawn at one size with the same settings share one GL and render context
(:meth:`OffscreenRenderer.view`). :func:`process_renderers` is the pool of the process.
"""

from __future__ import annotations

import copy
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.envs.render.gl_backend import new_context, select_backend
from arm4dof.envs.render.planes import plane_spacing_m
from arm4dof.errors import UsageError, moved_names

__all__ = ["OffscreenRenderer", "RendererPool", "process_renderers"]

#: Public names the split moved out of this module: importing one from here names its module now.
__getattr__ = moved_names(__name__, {"APT_PACKAGES": "arm4dof.envs.render.gl_check", "GLBackendError": "arm4dof.errors",
                                     "gl_context_made": "arm4dof.envs.render.gl_backend"})


class OffscreenRenderer:
    """RGB and depth images of one model from a fixed or free camera, offscreen.

    Args:
        model: The model; its ``<visual><global offwidth/offheight>`` bound the image size.
        width: Image width [px].
        height: Image height [px].
        camera: Camera name or id; -1 is MuJoCo's default free camera.
        max_geom: Scene capacity.
        shadows: Draw shadows and reflections; False renders two to three times faster (log images).
        multisample: Anti-alias with the model's ``offsamples``; False draws one sample per pixel
            (jagged edges, about half the time with software OpenGL: thumbnails).

    Planes are drawn with the grid of :func:`~arm4dof.envs.render.planes.plane_spacing_m` (coarser than the
    model's under directional lights only, where the picture is the same); the model itself is left as it was.

    Raises:
        UsageError: On a size beyond the offscreen buffer or an unknown camera (a ``ValueError``).
        GLBackendError: If no GL backend works.
    """

    def __init__(self, model: mujoco.MjModel, *, width: int, height: int, camera: int | str = -1,
                 max_geom: int = 1000, shadows: bool = True, multisample: bool = True) -> None:
        self.camera = self.check_args(model, width=width, height=height, camera=camera)
        self.model, self.width, self.height = model, int(width), int(height)
        self._owner: OffscreenRenderer | None = None  # a view's renderer (see view())
        self.backend, cls = select_backend()
        self._gl: Any = new_context(cls, self.width, self.height)
        self._gl.make_current()
        self._scene = mujoco.MjvScene(model, maxgeom=max_geom)
        if not shadows:
            self._scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            self._scene.flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._option = mujoco.MjvOption()
        # Read by MjrContext only, so the caller's model is restored: the samples, and the planes' grids (planes.py)
        samples, spacing = model.vis.quality.offsamples, model.geom_size[:, 2].copy()
        model.vis.quality.offsamples = samples if multisample else 0
        model.geom_size[:, 2] = plane_spacing_m(model)
        try:
            self._con: Any = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150.value)
        finally:
            model.vis.quality.offsamples, model.geom_size[:, 2] = samples, spacing
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN.value, self._con)
        self._con.readDepthMap = mujoco.mjtDepthMap.mjDEPTH_ZEROFAR
        self._rect = mujoco.MjrRect(0, 0, self.width, self.height)

    @staticmethod
    def check_args(model: mujoco.MjModel, *, width: int, height: int, camera: int | str) -> mujoco.MjvCamera:
        """Validate the image size and camera without touching OpenGL; return the camera.

        Raises:
            UsageError: On a size beyond the model's offscreen buffer or an unknown camera.
        """
        buf_w, buf_h = model.vis.global_.offwidth, model.vis.global_.offheight
        if not (0 < width <= buf_w and 0 < height <= buf_h):
            raise UsageError(f"width x height must be in 1..{buf_w} x 1..{buf_h} (the model's offscreen "
                             f"buffer), got {width} x {height}")
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera) if isinstance(camera, str) \
            else int(camera)
        if isinstance(camera, str) and cam_id < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise UsageError(f"unknown camera {camera!r}; the model has {names}")
        if not -1 <= cam_id < model.ncam:
            raise UsageError(f"camera id {cam_id} out of range [-1, {model.ncam})")
        cam = mujoco.MjvCamera()
        if cam_id == -1:
            cam.type = mujoco.mjtCamera.mjCAMERA_FREE
            mujoco.mjv_defaultFreeCamera(model, cam)
        else:
            cam.type, cam.fixedcamid = mujoco.mjtCamera.mjCAMERA_FIXED, cam_id
        return cam

    @property
    def closed(self) -> bool:
        """True after :meth:`close` (of the renderer a view was made from, for a view)."""
        return (self._owner or self)._con is None

    def view(self, camera: int | str) -> "OffscreenRenderer":
        """This renderer seen from another ``camera`` of its model: a renderer of the same class, size and
        settings that shares this one's GL context, MuJoCo render context and scene, so it costs no set-up
        (the render context, about 0.15 s of CPU with software OpenGL, is the price of a renderer). A view
        is closed with this renderer; its own :meth:`close` does nothing. Views of one renderer draw one
        after another (one GL context), never from two threads at once.

        Raises:
            UsageError: On an unknown camera.
            RuntimeError: After :meth:`close`.
        """
        if self.closed:
            raise RuntimeError("view() called after close()")
        cam = self.check_args(self.model, width=self.width, height=self.height, camera=camera)
        other = copy.copy(self)
        other.camera, other._owner = cam, self._owner or self
        return other

    def render(self, data: mujoco.MjData, *, depth: bool = False) -> NDArray:
        """Render ``data`` as a fresh array.

        Args:
            data: The simulation state to draw (its kinematics must be current).
            depth: Return depth [m] as ``(H, W)`` float32 instead of RGB ``(H, W, 3)`` uint8.

        Raises:
            RuntimeError: After :meth:`close`.
        """
        if self.closed:
            raise RuntimeError("render() called after close()")
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        if depth:
            raw = np.empty((self.height, self.width), dtype=np.float32)
            mujoco.mjr_readPixels(None, raw, self._rect, self._con)
            return np.flipud(self._linear_depth(raw)).copy()
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._con)
        return np.flipud(rgb).copy()

    def _linear_depth(self, raw: NDArray) -> NDArray:
        """Reversed-Z depth buffer (1 at near, 0 at far) to distance along the view axis [m]."""
        extent = self.model.stat.extent
        near, far = self.model.vis.map.znear * extent, self.model.vis.map.zfar * extent
        return (near * far / (near + raw.astype(np.float64) * (far - near))).astype(np.float32)

    def close(self) -> None:
        """Free the MuJoCo and GL contexts now; calling it again, or on a view, does nothing."""
        if self._owner is not None:
            return
        if self._con is not None:
            self._gl.make_current()
            self._con.free()
            self._con = None
        if self._gl is not None:
            self._gl.free()
            self._gl = None


class RendererPool:
    """Renderers kept for reuse across runs of the same model (each costs a GL context to set up).

    :meth:`get` returns one renderer per (renderer class, model contents, size, camera, shadows,
    multisample); the cameras of one (class, model contents, size, shadows, multisample) share one GL
    and render context (:meth:`OffscreenRenderer.view`). Renderers of a pool are closed by
    :meth:`close`, or on leaving its ``with`` block, never by their users.
    """

    def __init__(self) -> None:
        self._renderers: dict[tuple, dict[int | str, OffscreenRenderer]] = {}  # by context, then camera

    def get(self, model: mujoco.MjModel, *, width: int, height: int, camera: int | str,
            shadows: bool = True, multisample: bool = True,
            kind: type[OffscreenRenderer] = OffscreenRenderer) -> OffscreenRenderer:
        """The pool's renderer of class ``kind`` for this model and view, made on first use."""
        size = mujoco.mj_sizeModel(model)
        buf = np.zeros(size, dtype=np.uint8)
        mujoco.mj_saveModel(model, None, buf)
        key = (kind, hash(buf.tobytes()), int(width), int(height), bool(shadows), bool(multisample))
        views = self._renderers.setdefault(key, {})
        if camera not in views:
            first = next(iter(views.values()), None)
            views[camera] = kind(model, width=width, height=height, camera=camera, shadows=shadows,
                                 multisample=multisample) if first is None else first.view(camera)
        return views[camera]

    def close(self) -> None:
        """Close every renderer of the pool (idempotent)."""
        for views in self._renderers.values():
            for renderer in views.values():
                renderer.close()
        self._renderers.clear()

    def __enter__(self) -> "RendererPool":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


_process_pool: RendererPool | None = None


def process_renderers() -> RendererPool:
    """This process's :class:`RendererPool` (one renderer per view for the life of the process, the
    views of one image size sharing one GL context: a worker that draws many jobs sets it up once),
    made on first use. Its contexts end
    with the process (MuJoCo's EGL module ends the display at exit, before any exit hook could
    free them), or earlier with its :meth:`~RendererPool.close`."""
    global _process_pool
    if _process_pool is None:
        _process_pool = RendererPool()
    return _process_pool
