"""A run log's camera images: when each is due, its renderers, and the JPEG bytes (:class:`CameraImages`).

Image k of a log is due at k / rate seconds of simulated time and is drawn on the first logged sample at or
after that time, one image per named camera. Renderers are made on the first image (or taken from a
:class:`~arm4dof.envs.render.offscreen.RendererPool`), so that a log without images never touches OpenGL.
"""

from __future__ import annotations

import io

import mujoco
import numpy as np

from arm4dof.envs.render.offscreen import OffscreenRenderer, RendererPool
from arm4dof.errors import UsageError

__all__ = ["CameraImages", "check_image_rate", "check_range"]


def check_range(name: str, value: float, lo: float, hi: float = np.inf) -> float:
    """``value`` as a float, or :class:`UsageError` naming ``name`` unless it is finite and in ``[lo, hi]``."""
    if not np.isfinite(value) or not lo <= value <= hi:
        raise UsageError(f"{name} must be in [{lo}, {hi}], got {value}")
    return float(value)


def check_image_rate(rate_hz: float, timestep_s: float) -> float:
    """``rate_hz`` [Hz], or :class:`UsageError` above the physics rate 1/h: images are drawn at
    physics steps, so a higher rate would log one a step while the metadata named the higher rate."""
    rate_hz = check_range("image_rate_hz", rate_hz, 0.0)
    if rate_hz > 1.0 / timestep_s:
        raise UsageError(f"image_rate_hz (--image-hz) {rate_hz:g} Hz is above the physics rate 1/h = "
                         f"{1.0 / timestep_s:g} Hz (h = {timestep_s:g} s): at most one image per physics step")
    return rate_hz


class CameraImages:
    """The images of one log: ``rate_hz`` per simulated second [Hz] (0: none) of each of ``cameras`` (default
    every named camera of ``model``), ``width`` x ``height`` px, JPEG ``quality`` 1-95, drawn with or without
    shadows and reflections and multisampling, by renderers of ``pool`` (left open) or made here.

    Raises:
        UsageError: On a rate above the physics rate, a quality outside 1-95 or a camera or size the renderer
            refuses (checked only when there are images).
    """

    def __init__(self, model: mujoco.MjModel, *, rate_hz: float, cameras: list[str] | None, width: int, height: int,
                 quality: int, shadows: bool, multisample: bool, pool: RendererPool | None) -> None:
        self.model, self.rate_hz = model, check_image_rate(rate_hz, model.opt.timestep)
        self.quality = int(check_range("jpeg_quality", quality, 1, 95))
        self.cameras = [model.camera(i).name for i in range(model.ncam) if model.camera(i).name] \
            if cameras is None else list(cameras)
        self.size = (int(width), int(height))
        if self.rate_hz > 0:
            for cam in self.cameras:
                OffscreenRenderer.check_args(model, width=self.size[0], height=self.size[1], camera=cam)
        self._view = {"shadows": bool(shadows), "multisample": bool(multisample)}
        self._pool, self._renderers = pool, {}
        self._next_ns, self._k = 0, 0

    @property
    def settings(self) -> dict:
        """What shaped the images, for the log's metadata: rate, cameras, size, shadows and reflections,
        multisampling, JPEG quality."""
        return {"rate_hz": self.rate_hz, "cameras": list(self.cameras) if self.rate_hz > 0 else [],
                "width_px": self.size[0], "height_px": self.size[1], "shadows": self._view["shadows"],
                "reflections": self._view["shadows"], "multisample": self._view["multisample"],
                "jpeg_quality": self.quality}

    def due(self, t_ns: int) -> bool:
        """Whether a sample at ``t_ns`` [ns] draws images; if so the next image's time moves past it."""
        if self.rate_hz <= 0 or t_ns < self._next_ns:
            return False
        while self._next_ns <= t_ns:  # image k is due at k / rate, on the first step after it
            self._k += 1
            self._next_ns = int(round(self._k * 1e9 / self.rate_hz))
        return True

    def jpegs(self, data: mujoco.MjData) -> list[tuple[str, bytes]]:
        """``(camera, JPEG bytes)`` of every camera at ``data``'s state."""
        from PIL import Image  # pillow: imageio's own image backend

        out = []
        for cam in self.cameras:
            buf = io.BytesIO()
            Image.fromarray(self._renderer(cam).render(data)).save(buf, "JPEG", quality=self.quality)
            out.append((cam, buf.getvalue()))
        return out

    def _renderer(self, cam: str):
        if cam not in self._renderers and self._pool is not None:
            from arm4dof.envs.render.video import TracedRenderer  # render() as its base's; a video of the
            # same view in this process (arm4dof paper's workers) then shares its GL context
            self._renderers[cam] = self._pool.get(self.model, width=self.size[0], height=self.size[1], camera=cam,
                                                  kind=TracedRenderer, **self._view)
        elif cam not in self._renderers:
            self._renderers[cam] = OffscreenRenderer(self.model, width=self.size[0], height=self.size[1],
                                                     camera=cam, **self._view)
        return self._renderers[cam]

    def close(self) -> None:
        """Close the renderers made here (a pool's stay open)."""
        for renderer in () if self._pool is not None else self._renderers.values():
            renderer.close()
