"""Several runs side by side in one video: a grid of tiles, one run each, drawn in chunks of frames.

:func:`grid_plan` checks the arguments and reads the runs into a picklable :class:`GridPlan`;
:func:`grid_frames` draws a range of its frames (in a worker process, say); :class:`GridJobs` submits
the chunks and encodes them in order; :func:`write_grid_video` does all three.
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
from arm4dof.envs.logs.logged_trajectory import Trajectory
from arm4dof.envs.logs.outputs import check_outputs
from arm4dof.envs.render.encoder import check_even_size, check_video_args, check_video_path, encode_frames
from arm4dof.envs.render.offscreen import process_renderers
from arm4dof.envs.render.shared_frames import SharedFrames, put_frames
from arm4dof.envs.render.video import (TracedRenderer, as_trajectory, frame_count, log_paths, render_frames,
                                       default_camera, simplified_vertices, source_model)
from arm4dof.errors import UsageError

__all__ = ["GridPlan", "grid_plan", "grid_frames", "grid_frames_to_slot", "GRID_CHUNK_FRAMES", "GridJobs",
           "write_grid_video"]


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
    vertices: list[tuple[NDArray, NDArray]]  # per run: the path's and the trace's drawn vertices (indices)

    @property
    def size(self) -> tuple[int, int]:
        """The whole frame's (width, height) [px]."""
        return self.cols * self.tile_width, self.rows * self.tile_height


def grid_plan(sources: Sequence[Any], *, columns: int | None = None, fps: float = 30.0, tile_width: int = 320,
              tile_height: int = 240, camera: str | int | None = None, model: mujoco.MjModel | None = None,
              labels: Sequence[str] | None = None, speed: float = 1.0, clock: bool = False,
              trace_rgbas: Sequence[Sequence[float]] | None = None, shadows: bool = True,
              multisample: bool = True) -> GridPlan:
    """Check the arguments of :func:`write_grid_video` (but its output) and read its runs.

    Raises:
        UsageError: On a bad speed, size, rate or camera, or no run; without ``model``, if the run logs
            among ``sources`` were recorded on different models.
        ModelFileError: If the model a log names is missing or has changed (:func:`source_model`).
    """
    if not (np.isfinite(speed) and 1e-3 <= speed <= 1e3):
        raise UsageError(f"speed must be in [0.001, 1000], got {speed}")
    if not sources:
        raise UsageError("write_grid_video needs at least one run")
    m = model or _one_model(sources)
    camera = default_camera(m, camera)
    cols = columns or int(np.ceil(np.sqrt(len(sources))))
    rows = int(np.ceil(len(sources) / cols))
    check_video_args(m, width=tile_width, height=tile_height, fps=fps, camera=camera)
    check_even_size(cols * tile_width, rows * tile_height)
    trajs = [as_trajectory(s, m) for s in sources]
    colours = [None if trace_rgbas is None else np.asarray(c, dtype=np.float32) for c in trace_rgbas or trajs]
    cam = TracedRenderer.check_args(m, width=tile_width, height=tile_height, camera=camera)
    vertices = [simplified_vertices(t, m, cam, int(tile_height)) for t in trajs]  # once, not in every chunk
    return GridPlan(trajs=trajs, model=m, cols=cols, rows=rows, tile_width=int(tile_width),
                    tile_height=int(tile_height), camera=camera, fps=float(fps), speed=float(speed), clock=bool(clock),
                    labels=[labels[i] if labels else None for i in range(len(trajs))], colours=colours,
                    shadows=bool(shadows), multisample=bool(multisample),
                    n_frames=max(frame_count(t, fps / speed) for t in trajs), vertices=vertices)


def _one_model(sources: Sequence[Any]) -> mujoco.MjModel:
    """The model every source is replayed on (:func:`source_model`: a log's own, else the shipped arm).

    Raises:
        UsageError: If their kinematic trees differ (a grid's tiles share one model).
    """
    from arm4dof.controllers.reach_range import geometry_key

    logs = log_paths(sources)
    models = [source_model(p) for p in logs] + ([load_model()] if len(logs) < len(sources) else [])
    hashes = [geometry_key(m).hex() for m in models]  # the kinematic tree: motors, ranges and timestep may differ
    if len(set(hashes)) > 1:
        names = [str(p) for p in logs] + (["the other runs (the shipped arm)"] if len(logs) < len(sources) else [])
        groups = {h: [n for n, k in zip(names, hashes) if k == h] for h in dict.fromkeys(hashes)}
        raise UsageError("a grid replays every run on one model, but these were recorded on different ones: "
                         + "; ".join(f"{', '.join(v)} (geometry {h[:12]}...)" for h, v in groups.items()))
    return models[0]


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
                              speed=plan.speed, clock=plan.clock, trace_rgba=plan.colours[i], first=first, stop=stop,
                              vertices=plan.vertices[i])
        for frame, tile in zip(frames, tiles):
            frame[r * h:(r + 1) * h, c * w:(c + 1) * w] = tile
    return frames


#: Frames per job when a grid video is drawn in worker processes.
GRID_CHUNK_FRAMES = 8


def grid_frames_to_slot(plan: GridPlan, first: int, stop: int, key: int, slot: int) -> tuple[int, ...]:
    """:func:`grid_frames` in a forked worker, the frames copied into ``slot`` of the parent's
    :class:`~arm4dof.envs.render.shared_frames.SharedFrames` ``key`` instead of returned; returns their shape."""
    return put_frames(key, slot, grid_frames(plan, first, stop))


class GridJobs:
    """A grid video's frames in the making: :data:`GRID_CHUNK_FRAMES` a job, submitted now to
    ``submit`` (an executor's, say a :class:`~arm4dof.experiments.paper_pool.PaperPool`'s), or drawn
    here as :meth:`write` asks for them (``submit`` None); :meth:`write` encodes them in order.

    With ``shared`` (made before ``submit``'s workers were forked) the workers put each chunk into one
    of its slots instead of returning it (:func:`grid_frames_to_slot`), and at most ``shared.slots``
    chunks are in flight: the next is submitted once the frames of one have been encoded. A chunk that
    does not fit a slot is returned as without ``shared``.
    """

    def __init__(self, plan: GridPlan, submit: Callable[..., Future] | None = None,
                 shared: SharedFrames | None = None) -> None:
        self.plan = plan
        self._starts = list(range(0, plan.n_frames, GRID_CHUNK_FRAMES))
        width, height = plan.size
        fits = shared is not None and submit is not None and shared.fits(GRID_CHUNK_FRAMES, height, width)
        self._submit, self._shared = submit, shared if fits else None
        self._futures: dict[int, Future] | None = None if submit is None else {}
        window = len(self._starts) if self._shared is None else self._shared.slots
        for i in range(min(window, len(self._starts)) if submit is not None else 0):
            self._submit_chunk(i)

    def _submit_chunk(self, i: int) -> None:
        k = self._starts[i]
        if self._shared is None:
            self._futures[i] = self._submit(grid_frames, self.plan, k, k + GRID_CHUNK_FRAMES)
        else:
            self._futures[i] = self._submit(grid_frames_to_slot, self.plan, k, k + GRID_CHUNK_FRAMES, self._shared.key,
                                            i % self._shared.slots)

    def _frames(self) -> Iterator[NDArray]:
        for i, k in enumerate(self._starts):
            if self._futures is None:
                yield from grid_frames(self.plan, k, k + GRID_CHUNK_FRAMES)
            elif self._shared is None:
                yield from self._futures.pop(i).result()
            else:
                yield from self._shared.frames(i % self._shared.slots, self._futures.pop(i).result())
                if i + self._shared.slots < len(self._starts):  # this slot's frames are encoded: reuse it
                    self._submit_chunk(i + self._shared.slots)

    def cancel(self) -> None:
        """Drop the jobs not started yet."""
        for future in (self._futures or {}).values():
            future.cancel()

    def write(self, out: str | Path) -> int:
        """Encode every frame into ``out`` (through a temporary file; a failure leaves ``out`` as it was);
        return the frame count."""
        width, height = self.plan.size
        try:
            return encode_frames(self._frames(), out, width=width, height=height, fps=self.plan.fps)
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
    check_outputs({"the video": out}, {"a run log": log_paths(sources)})
    check_video_path(out)
    return GridJobs(grid_plan(sources, **options), submit).write(out)
