"""Crash-safe MCAP recording of a run: one file per run, log time = simulation time [ns].

Layers: :mod:`arm4dof.envs.logs.foxglove` builds messages, this module decides what to write
and when, :mod:`arm4dof.envs.logs.recorder_file` writes it to the locked file, and
:class:`arm4dof.envs.logs.sink.McapSink` feeds it the rollout's records (never from inside a
physics step).

Crash safety: messages go into zstd chunks; a background thread (the recorder's own, or one
:class:`~arm4dof.envs.logs.recorder_safety.Flusher` for many recorders) closes the open chunk
and flushes it to the OS at least every ``flush_interval_s`` of wall time (default 1 s), so
a SIGKILL loses at most the data since the last flush and ``arm4dof recover`` gets the
rest back. While recording from the main thread, SIGTERM and SIGINT raise
:class:`~arm4dof.envs.logs.recorder_safety.RecordingInterrupted` (a ``KeyboardInterrupt``)
*between* writes (:mod:`arm4dof.envs.logs.recorder_safety`), so the ``with`` block unwinds and
:meth:`Recorder.close` writes the summary and footer.

Use::

    with Recorder("run.mcap", model, metadata=mcap_metadata(record), controller="energy") as rec:
        rollout.sinks.append(McapSink(rec))
        rollout.run()
"""

from __future__ import annotations

import json
import threading
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from arm4dof.controllers.robot import Robot
from arm4dof.envs.logs import foxglove as fx
from arm4dof.envs.logs.camera_images import CameraImages, check_range
from arm4dof.envs.logs.recorder_file import RecorderFile, open_exclusive
from arm4dof.envs.logs.recorder_safety import SignalDeferral
from arm4dof.envs.render.offscreen import RendererPool
from arm4dof.errors import moved_names

__all__ = ["Recorder"]

#: Public names the split moved out of this module: importing one from here names its module now.
__getattr__ = moved_names(__name__, {"Flusher": "arm4dof.envs.logs.recorder_safety",
                                     "RecordingInterrupted": "arm4dof.envs.logs.recorder_safety"})


class Recorder(SignalDeferral, RecorderFile):
    """Write one run to one MCAP file (Foxglove protobuf schemas; see :mod:`arm4dof.envs.logs.foxglove`).

    Args:
        path: Output ``.mcap`` file; opened (locked, then truncated) now, so a bad path fails before the run.
            It is streamed in place, not through a temporary file: a killed run's log is there,
            under its own name, for ``arm4dof recover``. Callers refuse a path that is one of
            their inputs first (:func:`arm4dof.envs.logs.outputs.check_outputs`).
        model: The model being simulated.
        metadata: The ``arm4dof`` metadata record: :func:`~arm4dof.envs.logs.provenance.mcap_metadata`
            of the run's provenance record. The recorder adds ``images``: :attr:`image_settings` as
            JSON (rate, cameras, size, shadows and reflections, multisampling, JPEG quality).
        controller: Controller name put into ``/controller`` messages.
        site: The task site the run tracks (the logged tip); None: the model's default (``H``).
        image_rate_hz: JPEG camera images per simulated second on
            ``/camera/<name>/image/compressed``, at most the physics rate 1/h; 0 disables them (and OpenGL).
        cameras: Model camera names to image; default every named camera.
        image_width, image_height: Image size [px].
        image_shadows: Draw shadows and reflections in the images (off by default: two to three
            times faster to render, and a log's images are for orientation).
        image_multisample: Anti-alias the images (off by default: about half the render time with
            software OpenGL, for thumbnails).
        renderers: A :class:`~arm4dof.envs.render.offscreen.RendererPool` to take renderers from
            (and leave open) instead of making this recorder's own.
        jpeg_quality: JPEG quality, 1-95.
        scene_period_s: Simulated time between ``/arm/scene`` repeats (sent at the first sample too).
        flush_interval_s: Longest wall time between flushes, in (0, 1] s.
        chunk_size_bytes: Chunk size that closes a chunk early.
        handle_signals: Turn SIGTERM/SIGINT into
            :class:`~arm4dof.envs.logs.recorder_safety.RecordingInterrupted` (main thread only).
        flush_in_background: Flush from a thread of this recorder; False leaves :meth:`flush` to
            the owner (one thread can then serve many recorders, see
            :class:`~arm4dof.envs.logs.recorder_safety.Flusher`).

    Raises:
        OutputFileError: If ``path`` cannot be written (an ``OSError``). UsageError: On a bad option (a ``ValueError``),
            or a ``path`` another recorder is writing (it is locked while open, and left as it is).
    """

    def __init__(self, path: str | Path, model: mujoco.MjModel, *, metadata: dict[str, str] | None = None,
                 controller: str = "", image_rate_hz: float = 0.0, cameras: list[str] | None = None,
                 image_width: int = 320, image_height: int = 240, jpeg_quality: int = 85,
                 scene_period_s: float = 1.0, flush_interval_s: float = 1.0,
                 chunk_size_bytes: int = 512 * 1024, handle_signals: bool = True,
                 flush_in_background: bool = True, image_shadows: bool = False,
                 image_multisample: bool = False, renderers: RendererPool | None = None,
                 site: str | None = None) -> None:
        self.images = CameraImages(model, rate_hz=image_rate_hz, cameras=cameras, width=image_width,
                                   height=image_height, quality=jpeg_quality, shadows=image_shadows,
                                   multisample=image_multisample, pool=renderers)
        self.scene_period_s = check_range("scene_period_s", scene_period_s, 1e-9)
        self.flush_interval_s = check_range("flush_interval_s", flush_interval_s, 1e-3, 1.0)
        self.model, self.robot, self.controller = model, Robot(model) if site is None else Robot(model, site=site), controller
        self._names = fx.body_names(model)
        self._joints = [model.joint(int(j)).name or f"joint{j}" for j in model.dof_jntid]
        self._motors = [model.actuator(i).name or f"motor{i}" for i in range(model.nu)]
        self.path = Path(path)
        self._stream = open_exclusive(self.path)
        self._last_ns, self._next_scene_ns = -1, 0
        self._lock, self._stop = threading.Lock(), threading.Event()
        self._busy, self._pending, self._closed, self._old_handlers = False, 0, False, {}
        self._raised = False  # an interrupt already raised: later signals wait for close()
        self._failed: OSError | None = None  # a write to the file failed (a full disk): nothing more is written
        self._flusher = threading.Thread(target=self._flush_loop, name="mcap-flush", daemon=True)
        try:
            self._start(chunk_size_bytes, metadata, handle_signals, flush_in_background)
        except BaseException as exc:  # an interrupt (our own handler's, once installed) or a failure
            self._abandon(exc)
            raise

    def _start(self, chunk_size_bytes: int, metadata: dict[str, str] | None, handle_signals: bool,
               flush_in_background: bool) -> None:
        """The constructor past opening the file: the writer, the signal handlers, the flusher."""
        self.image_settings = self.images.settings
        try:
            self._open_writer(int(chunk_size_bytes), {**(metadata or {}), "images": json.dumps(self.image_settings)})
            self._stream.flush()  # the magic, header and metadata are on disk before the first sample
        except OSError as exc:  # a full disk
            self._failed = exc
            raise self._write_error() from exc
        if handle_signals:
            self._install_signals()
        if flush_in_background:
            self._flusher.start()

    def _abandon(self, exc: BaseException) -> None:
        """A constructor that did not finish: its handlers go back, its log gets what it has (closed,
        with ``exc`` as its end), so that no handler of a recorder nobody holds is left installed."""
        if hasattr(self, "_writer"):
            self.close(exc)
            return
        self._restore_signals()
        self._stream.close()

    # -- crash safety -------------------------------------------------------------------------

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_interval_s / 2):
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS. Never raises on a failed
        write (it runs on a flusher thread): the next :meth:`write_sample` or :meth:`close` does."""
        with self._lock:
            if self._dirty and not self._closed and self._failed is None:
                try:
                    self._writer.flush()
                except OSError as exc:
                    self._failed = exc
                    return
                self.flushed_message_count, self._dirty = self.message_count, False
                self.last_flush_wall_s = time.time()

    # -- writing ------------------------------------------------------------------------------

    def write_sample(self, data: mujoco.MjData, s: fx.StepSample) -> None:
        """Log one instant: joints, motors, tip, reference, every body's frame, and what is due.

        ``data`` must hold the kinematics (``xpos``, ``xquat``) of the instant ``s.time_s``.

        Raises:
            ValueError: If ``s.time_s`` is earlier than the previous sample's.
            RuntimeError: After :meth:`close`.
            OutputFileError: If a write to the file failed (now or in a flush), e.g. the disk is full.
        """
        if self._closed:
            raise RuntimeError("write after close()")
        if self._failed is not None:
            raise self._write_error() from self._failed
        t_ns = int(round(s.time_s * 1e9))
        if t_ns < self._last_ns:
            raise ValueError(f"sample time {s.time_s} s is earlier than the previous one")
        self._busy = True
        try:
            images = self._images(data, s.time_s, t_ns)
            effort = np.zeros(self.model.nv)
            effort[self.robot.act_dof] = s.torque_nm
            m = self._messages  # one message per topic, refilled at each sample (each is serialised in _put)
            with self._lock:
                self._put("/joint_states", fx.joint_states(self._joints, s, effort, m.get("/joint_states")), t_ns)
                self._put("/motors", fx.motor_states(self._motors, s, m.get("/motors")), t_ns)
                self._put("/tip", fx.tip_pose(s.time_s, s.tip_m, s.tip_quat, m.get("/tip")), t_ns)
                self._put("/tip/reference", fx.tip_pose(s.time_s, s.ref_m, None, m.get("/tip/reference")), t_ns)
                self._put("/tf", fx.frame_transforms(self.model, data, self._names, s.time_s, m.get("/tf")), t_ns)
                if s.criterion is not None:
                    self._put("/controller", fx.controller_state(self.controller, s, m.get("/controller")), t_ns)
                if t_ns >= self._next_scene_ns:
                    self._put("/arm/scene", fx.scene_update(self.model, self._names, s.time_s), t_ns)
                    self._next_scene_ns = t_ns + int(round(self.scene_period_s * 1e9))
                for topic, msg in images:
                    self._put(topic, msg, t_ns)
                self._last_ns, self._dirty = t_ns, True
        except OSError as exc:
            self._failed = exc
            raise self._write_error() from exc
        finally:
            self._busy = False
        self._raise_pending()

    def _images(self, data: mujoco.MjData, time_s: float, t_ns: int) -> list[tuple[str, Any]]:
        """The camera images due at ``t_ns`` (:class:`~.camera_images.CameraImages`), as messages by topic."""
        if not self.images.due(t_ns):
            return []
        out = []
        for cam, jpeg in self.images.jpegs(data):
            topic = f"/camera/{cam}/image/compressed"
            if topic not in self._channels:
                with self._lock:
                    self._register(topic, fx.CompressedImage)
            out.append((topic, fx.compressed_image(time_s, f"camera/{cam}", jpeg)))
        return out

    def close(self, exc: BaseException | None = None) -> int:
        """Write the end record (:func:`~arm4dof.envs.logs.provenance.run_ending` of ``exc``, the
        exception that ended the run, if one did), the summary and the footer, and close the file
        (idempotent); return the message count. A signal deferred meanwhile is raised at the end,
        unless an interrupt was raised already (the one that is ending the run).

        Raises:
            OutputFileError: If a write to the file failed (the file is closed all the same), unless
                ``exc`` is given: the run is already ending with that one.
        """
        self._busy = True  # first: from here on a signal waits for the end of close()
        if self._closed:
            return self.message_count
        try:
            self._stop.set()
            if self._flusher.is_alive():
                self._flusher.join()
            with self._lock:
                self._closed = True
                self._finish_file(exc)
            self.images.close()
            self._restore_signals()
        finally:
            self._busy = False
        if self._raised:
            self._pending = 0
        if self._failed is not None and exc is None:
            raise self._write_error() from self._failed
        self._raise_pending()
        return self.message_count

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        self.close(exc)
