"""H.264 video of runs: replay joint trajectories through the model, draw the paths, encode.

Nothing here simulates: a frame sets ``qpos`` from a logged trajectory, runs
``mj_forward`` and renders with :class:`arm4dof.envs.render.offscreen.OffscreenRenderer`, adding the
reference path (green) and the tip's trace so far (orange) to the scene as
``mjvScene`` user geoms. Frames are taken at ``t0 + k / fps``, so the video plays in
real time, and are encoded as H.264 yuv420p (:mod:`arm4dof.envs.render.encoder`). Several runs
side by side in one video: :mod:`arm4dof.envs.render.grid`.

Sources are a :class:`arm4dof.envs.logs.logged_trajectory.Trajectory`, a run log path (``.mcap``), or an
:class:`arm4dof.envs.core.simulate.Rollout` (anything with ``time_s``, ``q_rad``, ``tip_m``, ``ref_m``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Iterator, Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.assets import load_model
from arm4dof.errors import ModelError, UsageError

from arm4dof.envs.logs.logged_trajectory import Trajectory, read_trajectory
from arm4dof.envs.logs.outputs import check_outputs
from arm4dof.envs.render.encoder import check_video_args, check_video_path, encode_frames
from arm4dof.envs.render.offscreen import OffscreenRenderer
from arm4dof.envs.render.polyline import POLYLINE_TOLERANCE_PX, simplify_polyline

__all__ = ["MAX_FRAMES", "TracedRenderer", "as_trajectory", "frame_count", "render_frames", "write_video",
           "log_paths", "POLYLINE_TOLERANCE_PX", "simplify_polyline", "source_model", "default_camera",
           "simplified_vertices", "pixel_size_m"]

PATH_RGBA = np.array([0.1, 0.8, 0.2, 0.8], dtype=np.float32)
_ZERO3, _EYE9 = np.zeros(3), np.eye(3).ravel()
TRACE_RGBA = np.array([1.0, 0.5, 0.0, 1.0], dtype=np.float32)


class TracedRenderer(OffscreenRenderer):
    """:class:`OffscreenRenderer` that also draws polylines and a caption into each frame."""

    LINE_TYPE = mujoco.mjtGeom.mjGEOM_LINE

    def _polyline(self, points: NDArray, rgba: NDArray, radius_m: float, max_segments: int = 150) -> None:
        scn = self._scene
        if len(points) < 2:
            return
        idx = np.unique(np.linspace(0, len(points) - 1, min(len(points), max_segments + 1)).astype(int))
        for a, b in zip(points[idx[:-1]], points[idx[1:]]):
            if scn.ngeom >= scn.maxgeom:
                return
            geom = scn.geoms[scn.ngeom]
            mujoco.mjv_initGeom(geom, self.LINE_TYPE, _ZERO3, _ZERO3, _EYE9, rgba)
            width = radius_m if self.LINE_TYPE == mujoco.mjtGeom.mjGEOM_CAPSULE else 3.0  # lines: pixels
            mujoco.mjv_connector(geom, self.LINE_TYPE, width, a, b)
            scn.ngeom += 1

    def pixel_size_m(self, data: mujoco.MjData, points: NDArray) -> float:
        """:func:`pixel_size_m` of this renderer's camera and image height."""
        return pixel_size_m(self.model, data, self.camera, self.height, points, scene=self._scene)

    def render_traced(self, data: mujoco.MjData, *, path_m: NDArray | None = None,
                      trace_m: NDArray | None = None, label: str = "", note: str = "",
                      trace_rgba: NDArray | None = None) -> NDArray:
        """RGB ``(H, W, 3)`` of ``data`` with the reference path, the trace (in ``trace_rgba``, also
        shown as a swatch at the top right), a caption at the top left and a ``note`` (a clock, say)
        at the bottom left."""
        if self.closed:
            raise RuntimeError("render_traced() called after close()")
        self._gl.make_current()
        mujoco.mjv_updateScene(self.model, data, self._option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        if path_m is not None:
            self._polyline(np.asarray(path_m), PATH_RGBA, 0.008)
        if trace_m is not None:
            self._polyline(np.asarray(trace_m), TRACE_RGBA if trace_rgba is None else trace_rgba, 0.006)
        mujoco.mjr_render(self._rect, self._scene, self._con)
        if trace_rgba is not None:  # the run's colour, as a swatch in the top right corner beside the caption
            side = max(8, self.height // 12)
            swatch = mujoco.MjrRect(self.width - side - 6, self.height - side - 6, side, side)
            mujoco.mjr_rectangle(swatch, *(float(c) for c in trace_rgba[:3]), 1.0)
        for text, corner in ((label, mujoco.mjtGridPos.mjGRID_TOPLEFT), (note, mujoco.mjtGridPos.mjGRID_BOTTOMLEFT)):
            if text:
                mujoco.mjr_overlay(mujoco.mjtFont.mjFONT_NORMAL, corner, self._rect, text, "", self._con)
        rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        mujoco.mjr_readPixels(rgb, None, self._rect, self._con)
        return np.flipud(rgb).copy()


def pixel_size_m(model: mujoco.MjModel, data: mujoco.MjData, camera: mujoco.MjvCamera, height: int, points: NDArray,
                 *, scene: mujoco.MjvScene | None = None) -> float:
    """Side [m] of one pixel of an image ``height`` px high at the nearest of ``points`` [m] (N x 3), as
    ``camera`` sees ``data``: the frustum's height at unit distance, over the image height. Needs no GL
    (``scene``: one to reuse, else a small one is made)."""
    scene = mujoco.MjvScene(model, maxgeom=model.ngeom + 10) if scene is None else scene
    mujoco.mjv_updateScene(model, data, mujoco.MjvOption(), None, camera, mujoco.mjtCatBit.mjCAT_ALL.value, scene)
    eye = scene.camera[0]
    nearest_m = float(np.min(np.linalg.norm(np.asarray(points) - np.asarray(eye.pos), axis=1)))
    return (eye.frustum_top - eye.frustum_bottom) / eye.frustum_near * nearest_m / height


def as_trajectory(source: Any, model: mujoco.MjModel | None = None) -> Trajectory:
    """A :class:`Trajectory` from a Trajectory, an MCAP path, or a Rollout-like object."""
    if isinstance(source, Trajectory):
        return source
    if isinstance(source, (str, Path)):
        return read_trajectory(source)
    m = model or load_model()
    names = [m.joint(int(j)).name for j in m.dof_jntid]
    return Trajectory(np.asarray(source.time_s), names, np.asarray(source.q_rad), np.asarray(source.tip_m),
                      np.asarray(source.ref_m), label=getattr(source, "label", ""))


#: Most frames a video may have: 9.3 h of video at 30 fps, hours to render. More comes from a log time far
#: out (a damaged or forged one), not from a run.
MAX_FRAMES = 10**6


def frame_count(traj: Trajectory, fps: float) -> int:
    """Frames of a real-time video of ``traj``: its span plus one sample period, times ``fps``.

    Raises:
        UsageError: If that is more than :data:`MAX_FRAMES`, naming the span and the rate.
    """
    t = traj.time_s
    span = float(t[-1] - t[0] + (t[1] - t[0])) if len(t) > 1 else 0.0
    n = span * fps
    if not n <= MAX_FRAMES:
        raise UsageError(f"a video of {traj.label or 'the run'} ({span:.6g} s of log time, t = {t[0]:.6g} .. "
                         f"{t[-1]:.6g} s) at {fps:g} frames per simulated second would have {n:.3g} frames, more "
                         f"than {MAX_FRAMES}: lower the frame rate, or check the log's times")
    return max(1, int(round(n)))


def _qpos_index(model: mujoco.MjModel, names: Sequence[str]) -> NDArray:
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    if min(ids, default=0) < 0:
        raise ModelError(f"the model has no joint(s) {[n for n, i in zip(names, ids) if i < 0]} of the log: it was "
                         "recorded on another model; give that one with --model")
    return model.jnt_qposadr[ids]


def render_frames(traj: Trajectory, renderer: TracedRenderer, *, fps: float, n_frames: int | None = None,
                  label: str | None = None, speed: float = 1.0, clock: bool = False,
                  trace_rgba: NDArray | None = None, first: int = 0, stop: int | None = None,
                  vertices: tuple[NDArray, NDArray] | None = None) -> Iterator[NDArray]:
    """Yield the frames ``first`` to ``stop`` (default all ``n_frames``) of ``traj`` played at ``speed``
    (0.25: four times slower than real time); past its end, repeat its last pose; the last frame always
    shows the last sample (t = T). With ``clock``, each frame shows its simulated time.

    The reference path and the tip's trace so far are drawn through the vertices that
    :func:`simplify_polyline` keeps at :data:`POLYLINE_TOLERANCE_PX` of a pixel (each segment is a draw call):
    ``vertices``, if given (:func:`simplified_vertices` for this renderer's camera and height), else found here.
    """
    model = renderer.model
    data, qadr = mujoco.MjData(model), _qpos_index(model, traj.joint_names)
    n = frame_count(traj, fps / speed) if n_frames is None else n_frames
    path_idx, trace_idx = vertices or simplified_vertices(traj, model, renderer.camera, renderer.height)
    for k in range(first, n if stop is None else min(stop, n)):
        t = traj.time_s[0] + k * speed / fps
        i = max(0, int(np.searchsorted(traj.time_s, t + 1e-12, "right")) - 1) if k < n - 1 else len(traj.time_s) - 1
        data.qpos[qadr] = traj.q_rad[i]
        mujoco.mj_forward(model, data)
        note = f"t = {traj.time_s[i]:.3f} s" + (f"  ({speed:g}x)" if speed != 1.0 else "") if clock else ""
        trace = np.append(trace_idx[trace_idx < i], i)
        yield renderer.render_traced(data, path_m=traj.ref_m[path_idx], trace_m=traj.tip_m[trace], note=note,
                                     label=traj.label if label is None else label, trace_rgba=trace_rgba)


def simplified_vertices(traj: Trajectory, model: mujoco.MjModel, camera: mujoco.MjvCamera,
                        height: int) -> tuple[NDArray, NDArray]:
    """:func:`simplify_polyline`'s vertices of ``traj``'s reference path and tip trace, at
    :data:`POLYLINE_TOLERANCE_PX` of a pixel of an image ``height`` px high where ``camera`` sees them
    nearest (at the first pose); no GL needed."""
    data = mujoco.MjData(model)
    data.qpos[_qpos_index(model, traj.joint_names)] = traj.q_rad[0]
    mujoco.mj_forward(model, data)
    both = np.concatenate([traj.ref_m, traj.tip_m])
    tolerance_m = POLYLINE_TOLERANCE_PX * pixel_size_m(model, data, camera, height, both)
    return simplify_polyline(traj.ref_m, tolerance_m), simplify_polyline(traj.tip_m, tolerance_m)


def source_model(source: Any, model: mujoco.MjModel | None = None) -> mujoco.MjModel:
    """The model to replay ``source`` on: ``model`` if given; for a run log, the model it was recorded on
    (:func:`~arm4dof.envs.logs.log_model.log_model`); else the shipped arm."""
    if model is not None:
        return model
    if isinstance(source, (str, Path)):
        from arm4dof.envs.logs.log_model import log_model

        return log_model(source)
    return load_model()


def default_camera(model: mujoco.MjModel, camera: str | int | None) -> str | int:
    """``camera``; for None, the model's camera ``reach`` (the shipped arm's) or, if it has none, MuJoCo's
    free camera (-1)."""
    if camera is not None:
        return camera
    return "reach" if mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, "reach") >= 0 else -1


def log_paths(sources: Sequence[Any]) -> list[Path]:
    """The sources that are files (run logs), as paths: what a video must not overwrite."""
    return [Path(s) for s in sources if isinstance(s, (str, Path))]



def write_video(source: Any, out: str | Path, *, fps: float = 30.0, width: int = 640, height: int = 480,
                camera: str | int | None = None, model: mujoco.MjModel | None = None, label: str | None = None) -> int:
    """Write a real-time H.264 video of one run; return its frame count.

    The arguments are checked before the log is read, and ``out`` is written through a
    temporary file: a failure leaves no file (or the old one) under its name.

    Args:
        source: A Trajectory, an MCAP run log, or a Rollout.
        out: Output ``.mp4``. fps: Frames per second, from :data:`~arm4dof.envs.render.encoder.MIN_FPS`
            to :data:`~arm4dof.envs.render.encoder.MAX_FPS`.
            width, height: Frame size [px], even. camera: Model camera (None: :func:`default_camera`). model: The model; default the one a
            run log was recorded on (:func:`source_model`), the shipped arm for a Trajectory or Rollout.
        label: Caption (default none).

    Raises:
        UsageError: If ``out`` is the same file as the log, on a bad size, rate or camera, or more than
            :data:`MAX_FRAMES` frames.
        ModelFileError: If the model a log names is missing or has changed (:func:`source_model`).
    """
    check_outputs({"the video": out}, {"the run log": log_paths([source])})
    check_video_path(out)
    m = source_model(source, model)
    camera = default_camera(m, camera)
    check_video_args(m, width=width, height=height, fps=fps, camera=camera)
    traj = as_trajectory(source, m)
    frame_count(traj, fps)  # not too many, before anything is drawn
    renderer = TracedRenderer(m, width=width, height=height, camera=camera)
    return encode_frames(render_frames(traj, renderer, fps=fps, label=label or ""), out, width=width, height=height,
                   fps=fps, renderer=renderer)
