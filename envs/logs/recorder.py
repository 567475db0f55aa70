"""Crash-safe MCAP recording of a run: one file per run, log time = simulation time [ns].

Layers: :mod:`arm4dof.envs.logs.foxglove` builds messages, this module writes them, and
:class:`arm4dof.envs.logs.sink.McapSink` feeds it the rollout's records (never from inside a
physics step).

Crash safety: messages go into zstd chunks; a background thread closes the open chunk
and flushes it to the OS at least every ``flush_interval_s`` of wall time (default 1 s), so
a SIGKILL loses at most the data since the last flush and ``arm4dof recover`` gets the
rest back. While recording from the main thread, SIGTERM and SIGINT raise
:class:`RecordingInterrupted` (a ``KeyboardInterrupt``) *between* writes, so the ``with``
block unwinds and :meth:`Recorder.close` writes the summary and footer.

Use::

    with Recorder("run.mcap", model, metadata=mcap_metadata(record), controller="energy") as rec:
        rollout.sinks.append(McapSink(rec))
        rollout.run()
"""

from __future__ import annotations

import json
import signal
import threading
import time
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema
from arm4dof.controllers.robot import Robot
from arm4dof.envs.logs import foxglove as fx
from arm4dof.envs.logs.provenance import END_RECORD, run_ending
from arm4dof.envs.logs.camera_images import CameraImages, check_range
from arm4dof.envs.logs.outputs import open_locked
from arm4dof.envs.render.offscreen import RendererPool
from arm4dof.errors import OutputFileError

__all__ = ["Flusher", "Recorder", "RecordingInterrupted"]

_TOPICS = {"/joint_states": fx.JointStates, "/motors": fx.MotorStates, "/tip": fx.PoseInFrame,
           "/tip/reference": fx.PoseInFrame, "/tf": fx.FrameTransforms, "/arm/scene": fx.SceneUpdate,
           "/controller": fx.ControllerState}


class RecordingInterrupted(KeyboardInterrupt):
    """SIGTERM or SIGINT arrived while recording; the file was closed properly."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum

    def __reduce__(self):  # rebuilt from its signal, so that it crosses a process pool intact
        return type(self), (self.signum,)


class Recorder:
    """Write one run to one MCAP file (Foxglove protobuf schemas; see :mod:`arm4dof.envs.logs.foxglove`).

    Args:
        path: Output ``.mcap`` file; opened (truncated) and locked now, so a bad path, or one that another
            recorder is writing (a ``UsageError``), fails before the run.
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
        handle_signals: Turn SIGTERM/SIGINT into :class:`RecordingInterrupted` (main thread only).
        flush_in_background: Flush from a thread of this recorder; False leaves :meth:`flush` to
            the owner (one thread can then serve many recorders, see :class:`Flusher`).

    Raises:
        OutputFileError: If ``path`` cannot be written (an ``OSError``). UsageError: On a bad option (a ``ValueError``).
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
        try:
            self._stream = open_locked(self.path, "MCAP file")  # a second recorder of this file is refused
        except OSError as exc:
            raise OutputFileError(f"cannot write MCAP file {self.path}: {exc.strerror or exc}") from exc
        self._last_ns, self._next_scene_ns = -1, 0
        self._lock, self._stop = threading.Lock(), threading.Event()
        self._busy, self._pending, self._closed, self._old_handlers = False, 0, False, {}
        self._raised = False  # an interrupt already raised: later signals wait for close()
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
        self._open_writer(int(chunk_size_bytes), {**(metadata or {}), "images": json.dumps(self.image_settings)})
        self._stream.flush()  # the magic, header and metadata are on disk before the first sample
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
        for signum, handler in self._old_handlers.items():
            signal.signal(signum, handler)
        self._stream.close()

    def _open_writer(self, chunk_size: int, metadata: dict[str, str]) -> None:
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="arm4dof (mcap + mcap-protobuf-support)")
        self._writer.add_metadata("arm4dof", {str(k): str(v) for k, v in metadata.items()})
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._messages: dict[str, Any] = {}  # the last message of each topic, refilled by the next sample
        self.message_counts: dict[str, int] = {}
        self.message_count = self.flushed_message_count = 0
        self.last_flush_wall_s, self._dirty = time.time(), False
        for topic, cls in _TOPICS.items():
            self._register(topic, cls)

    def _register(self, topic: str, cls: type) -> None:
        name = cls.DESCRIPTOR.full_name
        if name not in self._schema_ids:
            self._schema_ids[name] = register_schema(self._writer, cls)
        schema_id = self._schema_ids[name]
        self._channels[topic] = self._writer.register_channel(topic, "protobuf", schema_id)
        self.message_counts[topic] = 0

    # -- crash safety -------------------------------------------------------------------------

    def _install_signals(self) -> None:
        """Handle SIGTERM and SIGINT (main thread only), each old handler recorded before its
        replacement is installed, so that :meth:`close` restores every one it replaced."""
        if threading.current_thread() is not threading.main_thread():
            return
        for signum in (signal.SIGTERM, signal.SIGINT):
            self._old_handlers[signum] = signal.getsignal(signum)
            signal.signal(signum, self._on_signal)

    def _on_signal(self, signum: int, frame: Any) -> None:
        # Never unwind through the writer: raise after the next write instead. Once
        # one interrupt is on its way out, a second (a stopping pool's repeated SIGTERM) waits: it
        # must not cut short the unwinding before close() has restored the handlers.
        if self._busy or self._raised:
            self._pending = signum
        else:
            self._raised = True
            raise RecordingInterrupted(signum)

    def _flush_loop(self) -> None:
        while not self._stop.wait(self.flush_interval_s / 2):
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand everything written so far to the OS."""
        with self._lock:
            if self._dirty and not self._closed:
                self._writer.flush()
                self.flushed_message_count, self._dirty = self.message_count, False
                self.last_flush_wall_s = time.time()

    # -- writing ------------------------------------------------------------------------------

    def _put(self, topic: str, msg: Any, t_ns: int) -> None:
        self._messages.setdefault(topic, msg)
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=msg.SerializeToString(),
                                 publish_time=t_ns, sequence=self.message_counts[topic])
        self.message_counts[topic] += 1
        self.message_count += 1

    def write_sample(self, data: mujoco.MjData, s: fx.StepSample) -> None:
        """Log one instant: joints, motors, tip, reference, every body's frame, and what is due.

        ``data`` must hold the kinematics (``xpos``, ``xquat``) of the instant ``s.time_s``.

        Raises:
            ValueError: If ``s.time_s`` is earlier than the previous sample's.
            RuntimeError: After :meth:`close`.
        """
        if self._closed:
            raise RuntimeError("write after close()")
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

    def _raise_pending(self) -> None:
        if self._pending:
            signum, self._pending, self._raised = self._pending, 0, True
            raise RecordingInterrupted(signum)

    def close(self, exc: BaseException | None = None) -> int:
        """Write the end record (:func:`~arm4dof.envs.logs.provenance.run_ending` of ``exc``, the
        exception that ended the run, if one did), the summary and the footer, and close the file
        (idempotent); return the message count. A signal deferred meanwhile is raised at the end,
        unless an interrupt was raised already (the one that is ending the run)."""
        self._busy = True  # first: from here on a signal waits for the end of close()
        if self._closed:
            return self.message_count
        try:
            self._stop.set()
            if self._flusher.is_alive():
                self._flusher.join()
            with self._lock:
                self._closed = True
                last_s = self._last_ns * 1e-9 if self._last_ns >= 0 else None
                self._writer.add_metadata(END_RECORD, run_ending(exc, last_s))
                self._writer.finish()
                self._stream.close()
            self.images.close()
            for signum, handler in self._old_handlers.items():
                signal.signal(signum, handler)
        finally:
            self._busy = False
        if self._raised:
            self._pending = 0
        self._raise_pending()
        return self.message_count

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, exc_type: Any, exc: BaseException | None, tb: Any) -> None:
        self.close(exc)


class Flusher:
    """One background thread that flushes many recorders (made with ``flush_in_background=False``)
    at least every ``interval_s`` of wall time; a context manager."""

    def __init__(self, recorders: list[Recorder], interval_s: float = 1.0) -> None:
        self.recorders, self.interval_s = recorders, check_range("interval_s", interval_s, 1e-3, 1.0)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mcap-flush-all", daemon=True)

    def _loop(self) -> None:
        while not self._stop.wait(self.interval_s / 2):
            for rec in self.recorders:
                rec.flush()

    def __enter__(self) -> "Flusher":
        if self.recorders:
            self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join()
