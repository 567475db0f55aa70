"""H.264 video of runs: replay joint trajectories through the model, draw the paths, encode.

Nothing here simulates: a frame sets ``qpos`` from a logged trajectory, runs
``mj_forward`` and renders with :class:`arm4dof.envs.render.offscreen.OffscreenRenderer`, adding the
reference path (green) and the tip's trace so far (orange) to the scene as
``mjvScene`` user geoms. Frames are taken at ``t0 + k / fps``, so the video plays in
real time, and are encoded as H.264 yuv420p through ``imageio-ffmpeg``.

Sources are a :class:`arm4dof.envs.logs.mcap_io.Trajectory`, a run log path (``.mcap``), or an
:class:`arm4dof.envs.core.simulate.Rollout` (anything with ``time_s``, ``q_rad``, ``tip_m``, ``ref_m``).
"""

from __future__ import annotations

from concurrent.futures import Future
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable, Iterator, Sequence

import mujoco
import numpy as np
from numpy.typing import NDArray

from arm4dof.assets import load_model
from arm4dof.errors import ModelError, UsageError

from arm4dof.envs.logs.mcap_io import Trajectory, read_trajectory
from arm4dof.envs.logs.outputs import AtomicOutput, check_outputs
from arm4dof.envs.render.offscreen import OffscreenRenderer, process_renderers
from arm4dof.envs.render.polyline import POLYLINE_TOLERANCE_PX, simplify_polyline

__all__ = ["TracedRenderer", "as_trajectory", "frame_count", "render_frames", "write_video",
           "write_grid_video", "GridPlan", "GridJobs", "grid_plan", "grid_frames", "GRID_CHUNK_FRAMES",
           "POLYLINE_TOLERANCE_PX", "simplify_polyline", "ENCODER_SETTINGS", "VideoEncoder", "check_video_args", "check_video_path", "MAX_FPS",
           "MAX_FRAME_PX", "VIDEO_SUFFIXES"]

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
        """Side [m] of one pixel of this renderer's image at the nearest of ``points`` [m] (N x 3),
        as its camera sees ``data``: the frustum's height at unit distance, over the image height."""
        mujoco.mjv_updateScene(self.model, data, self._option, None, self.camera,
                               mujoco.mjtCatBit.mjCAT_ALL.value, self._scene)
        eye = self._scene.camera[0]
        nearest_m = float(np.min(np.linalg.norm(np.asarray(points) - np.asarray(eye.pos), axis=1)))
        return (eye.frustum_top - eye.frustum_bottom) / eye.frustum_near * nearest_m / self.height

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


def frame_count(traj: Trajectory, fps: float) -> int:
    """Frames of a real-time video of ``traj``: its span plus one sample period, times ``fps``."""
    t = traj.time_s
    span = float(t[-1] - t[0] + (t[1] - t[0])) if len(t) > 1 else 0.0
    return max(1, int(round(span * fps)))


def _qpos_index(model: mujoco.MjModel, names: Sequence[str]) -> NDArray:
    ids = [mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, n) for n in names]
    if min(ids, default=0) < 0:
        raise ModelError(f"the model has no joint(s) {[n for n, i in zip(names, ids) if i < 0]}")
    return model.jnt_qposadr[ids]


def render_frames(traj: Trajectory, renderer: TracedRenderer, *, fps: float, n_frames: int | None = None,
                  label: str | None = None, speed: float = 1.0, clock: bool = False,
                  trace_rgba: NDArray | None = None, first: int = 0, stop: int | None = None) -> Iterator[NDArray]:
    """Yield the frames ``first`` to ``stop`` (default all ``n_frames``) of ``traj`` played at ``speed``
    (0.25: four times slower than real time); past its end, repeat its last pose; the last frame always
    shows the last sample (t = T). With ``clock``, each frame shows its simulated time.

    The reference path and the tip's trace so far are drawn through the vertices that
    :func:`simplify_polyline` keeps at :data:`POLYLINE_TOLERANCE_PX` of a pixel (each segment is a draw call).
    """
    model = renderer.model
    data, qadr = mujoco.MjData(model), _qpos_index(model, traj.joint_names)
    n = frame_count(traj, fps / speed) if n_frames is None else n_frames
    path_idx, trace_idx = _simplified(traj, renderer, data, qadr)
    for k in range(first, n if stop is None else min(stop, n)):
        t = traj.time_s[0] + k * speed / fps
        i = max(0, int(np.searchsorted(traj.time_s, t + 1e-12, "right")) - 1) if k < n - 1 else len(traj.time_s) - 1
        data.qpos[qadr] = traj.q_rad[i]
        mujoco.mj_forward(model, data)
        note = f"t = {traj.time_s[i]:.3f} s" + (f"  ({speed:g}x)" if speed != 1.0 else "") if clock else ""
        trace = np.append(trace_idx[trace_idx < i], i)
        yield renderer.render_traced(data, path_m=traj.ref_m[path_idx], trace_m=traj.tip_m[trace], note=note,
                                     label=traj.label if label is None else label, trace_rgba=trace_rgba)


def _simplified(traj: Trajectory, renderer: TracedRenderer, data: mujoco.MjData, qadr: NDArray) -> tuple[NDArray, NDArray]:
    """:func:`simplify_polyline`'s vertices of ``traj``'s reference path and tip trace, at
    :data:`POLYLINE_TOLERANCE_PX` of a pixel where the camera sees them nearest (at the first pose)."""
    data.qpos[qadr] = traj.q_rad[0]
    mujoco.mj_forward(renderer.model, data)
    both = np.concatenate([traj.ref_m, traj.tip_m])
    tolerance_m = POLYLINE_TOLERANCE_PX * renderer.pixel_size_m(data, both)
    return simplify_polyline(traj.ref_m, tolerance_m), simplify_polyline(traj.tip_m, tolerance_m)


#: Highest frame rate [1/s]: the shipped arm is sampled at 1 kHz, so more frames only repeat poses.
MAX_FPS = 1000.0
#: Containers the H.264 encoder writes, by file suffix.
VIDEO_SUFFIXES = (".mp4", ".mkv", ".mov", ".avi")
#: Largest frame side of a video [px] (a grid's whole frame included).
MAX_FRAME_PX = 8192


def _check_even(width: int, height: int) -> None:
    if width % 2 or height % 2:
        raise UsageError(f"yuv420p needs an even width and height, got {width} x {height}")
    if max(width, height) > MAX_FRAME_PX:
        raise UsageError(f"a video frame of {width} x {height} px is larger than {MAX_FRAME_PX} px on a side")


def check_video_path(out: str | Path) -> None:
    """Refuse a video output that is a directory or whose suffix names no container the encoder writes.

    Raises:
        UsageError: Naming the path and the suffixes that work.
    """
    path = Path(out)
    if path.is_dir():
        raise UsageError(f"the video output {path} is a directory; give a file such as {path / 'run.mp4'}")
    if path.suffix.lower() not in VIDEO_SUFFIXES:
        raise UsageError(f"the video output {path} must end in one of {', '.join(VIDEO_SUFFIXES)}")


def check_video_args(model: mujoco.MjModel, *, width: int, height: int, fps: float, camera: str | int) -> None:
    """Validate a video's frame size, frame rate and camera without OpenGL or any file.

    Raises:
        UsageError: On an odd or too large size, a frame rate outside (0, :data:`MAX_FPS`],
            or an unknown camera.
    """
    if not (np.isfinite(fps) and 0 < fps <= MAX_FPS):
        raise UsageError(f"the video frame rate must be in (0, {MAX_FPS:g}] fps, got {fps:g}")
    _check_even(width, height)
    OffscreenRenderer.check_args(model, width=width, height=height, camera=camera)


#: The H.264 encoder's settings (ffmpeg's libx264), as every video is written.
ENCODER_SETTINGS = {"codec": "libx264", "pix_fmt": "yuv420p", "crf": 20, "preset": "veryfast"}


class VideoEncoder:
    """H.264 yuv420p writer (``imageio-ffmpeg``) into a temporary file beside ``out``, which
    becomes ``out`` on :meth:`close`; :meth:`abort` (or a failure) leaves ``out`` as it was.

    Raises:
        UsageError: If the width or height is odd (a ``ValueError``).
        OSError: If no file can be written beside ``out``.
    """

    def __init__(self, out: str | Path, *, width: int, height: int, fps: float) -> None:
        import imageio_ffmpeg

        _check_even(width, height)
        self.out, self._file = Path(out), AtomicOutput(out, "video file")
        try:
            enc = ENCODER_SETTINGS
            self._gen = imageio_ffmpeg.write_frames(str(self._file.tmp), (width, height), fps=fps, codec=enc["codec"],
                                                    pix_fmt_in="rgb24", pix_fmt_out=enc["pix_fmt"], quality=None,
                                                    macro_block_size=1, ffmpeg_log_level="error",
                                                    output_params=["-crf", str(enc["crf"]), "-preset", enc["preset"]])
            self._gen.send(None)
        except BaseException:
            self._file.discard()
            raise
        self.frames = 0

    def write(self, frame: NDArray) -> None:
        """Append one RGB ``(H, W, 3)`` uint8 frame."""
        self._gen.send(np.ascontiguousarray(frame, dtype=np.uint8))
        self.frames += 1

    def close(self) -> int:
        """Finish the file and put it in place; return the number of frames written."""
        try:
            self._gen.close()
        except BaseException:
            self._file.discard()
            raise
        self._file.commit()
        return self.frames

    def abort(self) -> None:
        """Stop ffmpeg and delete the unfinished file (without imageio-ffmpeg's warning that it has no frames:
        it is being thrown away)."""
        import logging

        log = logging.getLogger("imageio_ffmpeg")
        was, log.disabled = log.disabled, True
        try:
            self._gen.close()
        except Exception:  # noqa: BLE001 - the file is being thrown away
            pass
        finally:
            log.disabled = was
        self._file.discard()


def _log_paths(sources: Sequence[Any]) -> list[Path]:
    return [Path(s) for s in sources if isinstance(s, (str, Path))]


def _encode(frames: Iterator[NDArray], out: str | Path, *, width: int, height: int, fps: float,
            renderer: OffscreenRenderer | None = None) -> int:
    """Encode ``frames`` into ``out`` and close ``renderer`` (if given); on any failure ``out`` is untouched."""
    try:
        enc = VideoEncoder(out, width=width, height=height, fps=fps)
    except BaseException:
        if renderer is not None:
            renderer.close()
        raise
    try:
        for frame in frames:
            enc.write(frame)
    except BaseException:
        enc.abort()
        raise
    finally:
        if renderer is not None:
            renderer.close()
    return enc.close()


def write_video(source: Any, out: str | Path, *, fps: float = 30.0, width: int = 640, height: int = 480,
                camera: str | int = "reach", model: mujoco.MjModel | None = None, label: str | None = None) -> int:
    """Write a real-time H.264 video of one run; return its frame count.

    The arguments are checked before the log is read, and ``out`` is written through a
    temporary file: a failure leaves no file (or the old one) under its name.

    Args:
        source: A Trajectory, an MCAP run log, or a Rollout.
        out: Output ``.mp4``. fps: Frames per second, at most :data:`MAX_FPS`. width, height:
            Frame size [px], even. camera: Model camera. model: The model; default the shipped arm.
        label: Caption (default none).

    Raises:
        UsageError: If ``out`` is the same file as the log, or on a bad size, rate or camera.
    """
    check_outputs({"the video": out}, {"the run log": _log_paths([source])})
    check_video_path(out)
    m = model or load_model()
    check_video_args(m, width=width, height=height, fps=fps, camera=camera)
    traj = as_trajectory(source, m)
    renderer = TracedRenderer(m, width=width, height=height, camera=camera)
    return _encode(render_frames(traj, renderer, fps=fps, label=label or ""), out, width=width, height=height,
                   fps=fps, renderer=renderer)


@dataclass
class GridPlan:
    """What a grid video draws: checked runs and settings (see :func:`write_grid_video`); picklable,
    so that worker processes can draw its frames (:func:`grid_frames`)."""

    trajs: list[Trajectory]
    model: mujoco.MjModel
    cols: int
    rows: int
    tile_width: int
    tile_height: int
    camera: str | int
    fps: float
    speed: float
    clock: bool
    labels: list[str | None]
    colours: list[NDArray | None]
    shadows: bool
    multisample: bool
    n_frames: int

    @property
    def size(self) -> tuple[int, int]:
        """The whole frame's (width, height) [px]."""
        return self.cols * self.tile_width, self.rows * self.tile_height


def grid_plan(sources: Sequence[Any], *, columns: int | None = None, fps: float = 30.0, tile_width: int = 320,
              tile_height: int = 240, camera: str | int = "reach", model: mujoco.MjModel | None = None,
              labels: Sequence[str] | None = None, speed: float = 1.0, clock: bool = False,
              trace_rgbas: Sequence[Sequence[float]] | None = None, shadows: bool = True,
              multisample: bool = True) -> GridPlan:
    """Check the arguments of :func:`write_grid_video` (but its output) and read its runs.

    Raises:
        UsageError: On a bad speed, size, rate or camera, or no run.
    """
    if not (np.isfinite(speed) and 1e-3 <= speed <= 1e3):
        raise UsageError(f"speed must be in [0.001, 1000], got {speed}")
    if not sources:
        raise UsageError("write_grid_video needs at least one run")
    m = model or load_model()
    cols = columns or int(np.ceil(np.sqrt(len(sources))))
    rows = int(np.ceil(len(sources) / cols))
    check_video_args(m, width=tile_width, height=tile_height, fps=fps, camera=camera)
    _check_even(cols * tile_width, rows * tile_height)
    trajs = [as_trajectory(s, m) for s in sources]
    colours = [None if trace_rgbas is None else np.asarray(c, dtype=np.float32) for c in trace_rgbas or trajs]
    return GridPlan(trajs=trajs, model=m, cols=cols, rows=rows, tile_width=int(tile_width),
                    tile_height=int(tile_height), camera=camera, fps=float(fps), speed=float(speed), clock=bool(clock),
                    labels=[labels[i] if labels else None for i in range(len(trajs))], colours=colours,
                    shadows=bool(shadows), multisample=bool(multisample),
                    n_frames=max(frame_count(t, fps / speed) for t in trajs))


def grid_frames(plan: GridPlan, first: int, stop: int) -> list[NDArray]:
    """Frames ``first`` to ``stop`` of ``plan``'s video, drawn with this process's renderer for its view
    (:func:`~arm4dof.envs.render.offscreen.process_renderers`)."""
    renderer = process_renderers().get(plan.model, width=plan.tile_width, height=plan.tile_height,
                                       camera=plan.camera, shadows=plan.shadows, multisample=plan.multisample,
                                       kind=TracedRenderer)
    stop = min(stop, plan.n_frames)
    w, h = plan.tile_width, plan.tile_height
    frames = [np.zeros((plan.rows * h, plan.cols * w, 3), dtype=np.uint8) for _ in range(first, stop)]
    for i, traj in enumerate(plan.trajs):
        r, c = divmod(i, plan.cols)
        tiles = render_frames(traj, renderer, fps=plan.fps, n_frames=plan.n_frames, label=plan.labels[i],
                              speed=plan.speed, clock=plan.clock, trace_rgba=plan.colours[i], first=first, stop=stop)
        for frame, tile in zip(frames, tiles):
            frame[r * h:(r + 1) * h, c * w:(c + 1) * w] = tile
    return frames


#: Frames per job when a grid video is drawn in worker processes.
GRID_CHUNK_FRAMES = 8


class GridJobs:
    """A grid video's frames in the making: :data:`GRID_CHUNK_FRAMES` a job, submitted now to
    ``submit`` (an executor's, say a :class:`~arm4dof.experiments.paper_pool.PaperPool`'s), or drawn
    here as :meth:`write` asks for them (``submit`` None); :meth:`write` encodes them in order."""

    def __init__(self, plan: GridPlan, submit: Callable[..., Future] | None = None) -> None:
        self.plan = plan
        starts = range(0, plan.n_frames, GRID_CHUNK_FRAMES)
        self._starts = list(starts)
        self._futures = None if submit is None else [submit(grid_frames, plan, k, k + GRID_CHUNK_FRAMES)
                                                     for k in starts]

    def _frames(self) -> Iterator[NDArray]:
        for i, k in enumerate(self._starts):
            chunk = grid_frames(self.plan, k, k + GRID_CHUNK_FRAMES) if self._futures is None else \
                self._futures[i].result()
            yield from chunk

    def cancel(self) -> None:
        """Drop the jobs not started yet."""
        for future in self._futures or ():
            future.cancel()

    def write(self, out: str | Path) -> int:
        """Encode every frame into ``out`` (through a temporary file; a failure leaves ``out`` as it was);
        return the frame count."""
        width, height = self.plan.size
        try:
            return _encode(self._frames(), out, width=width, height=height, fps=self.plan.fps)
        finally:
            self.cancel()


def write_grid_video(sources: Sequence[Any], out: str | Path, *, submit: Callable[..., Future] | None = None,
                     **options: Any) -> int:
    """Write several runs side by side in one video at ``speed`` (1: real time); return its frames.

    ``options`` are :func:`grid_plan`'s: ``columns`` (default ceil(sqrt(n))), ``fps``, ``tile_width``,
    ``tile_height``, ``camera``, ``model``, ``labels``, ``speed``, ``clock``, ``trace_rgbas``, ``shadows``
    and ``multisample``. Tiles fill rows of ``columns``; a run shorter than the longest holds its last pose.
    Each tile is captioned with ``labels[i]`` or the run's label (an MCAP file's stem), draws its tip
    trace in ``trace_rgbas[i]`` and, with ``clock``, its simulated time. ``shadows=False`` skips shadows
    and reflections (four to five times faster with software OpenGL), ``multisample=False`` anti-aliasing
    (about half the rest). With ``submit``, the frames are drawn in its workers (:class:`GridJobs`).
    Checks and the output file as in :func:`write_video`.
    """
    check_outputs({"the video": out}, {"a run log": _log_paths(sources)})
    check_video_path(out)
    return GridJobs(grid_plan(sources, **options), submit).write(out)
