"""The file layer of a recorder: the locked output file, and the MCAP writer's channels and records.

:func:`open_exclusive` opens a run's ``.mcap`` under an exclusive lock before truncating it, so
that a second recorder of the same path is refused without touching the first one's log.
:class:`RecorderFile` is what :class:`~arm4dof.envs.logs.recorder.Recorder` writes through: it
starts the zstd-chunked MCAP writer with the run's metadata, registers one protobuf channel per
topic (:data:`TOPICS`, and camera topics as they come), adds messages with log time = publish time
[ns], and ends the file with the end record, the summary and the footer. A failed write (a full
disk) is kept, never retried, and reported as one :class:`~arm4dof.errors.OutputFileError` naming
the file.
"""

from __future__ import annotations

import errno
import os
import stat
import time
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from arm4dof.envs.logs import foxglove as fx
from arm4dof.envs.logs.provenance import END_RECORD, run_ending
from arm4dof.errors import OutputFileError, UsageError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = ["TOPICS", "RecorderFile", "open_exclusive"]

#: The topics every log has, with their Foxglove message classes (camera topics are added on first use).
TOPICS = {"/joint_states": fx.JointStates, "/motors": fx.MotorStates, "/tip": fx.PoseInFrame,
          "/tip/reference": fx.PoseInFrame, "/tf": fx.FrameTransforms, "/arm/scene": fx.SceneUpdate,
          "/controller": fx.ControllerState}


def open_exclusive(path: Path):
    """Open ``path`` for writing under an exclusive ``flock`` (held until the file is closed), then truncate it.

    The lock is taken before truncating, so a second recorder of the same file (another run given the same
    ``--mcap``) is refused without touching the first one's log. Without ``fcntl`` (Windows) there is no lock.

    Raises:
        UsageError: If another recorder holds the file, or it is a FIFO or socket. OutputFileError: If it cannot be
            written.
    """
    not_a_file = UsageError(f"MCAP file {path} is not a regular file (a FIFO or socket, in which the writer cannot "
                            "seek): give a file path")
    try:  # non-blocking: opening a FIFO for writing would wait for a reader (none: ENXIO)
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | getattr(os, "O_NONBLOCK", 0), 0o666)
    except OSError as exc:
        if exc.errno == errno.ENXIO:
            raise not_a_file from None
        raise OutputFileError(f"cannot write MCAP file {path}: {exc.strerror or exc}") from exc
    try:
        mode = os.fstat(fd).st_mode
        if not (stat.S_ISREG(mode) or stat.S_ISCHR(mode)):
            raise not_a_file
        os.set_blocking(fd, True)
        _lock(fd, path)
        if stat.S_ISREG(mode):  # not /dev/null, which cannot be truncated
            os.ftruncate(fd, 0)
        return os.fdopen(fd, "wb")
    except OSError as exc:
        os.close(fd)
        raise OutputFileError(f"cannot write MCAP file {path}: {exc.strerror or exc}") from exc
    except BaseException:
        os.close(fd)
        raise


def _lock(fd: int, path: Path) -> None:
    """Take an exclusive ``flock`` on ``fd``; a filesystem that has no locks (some network ones) is written unlocked.

    Raises:
        UsageError: If another recorder holds the file.
    """
    if fcntl is None:  # pragma: no cover - Windows
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        raise UsageError(f"MCAP file {path} is being written by another recorder (another run given the same path?); "
                         "wait for it to end or choose another path") from None
    except OSError:  # ENOLCK, EOPNOTSUPP: no locking there
        pass


class RecorderFile:
    """The MCAP writing of a recorder, which sets ``path`` (the file), ``_stream`` (from
    :func:`open_exclusive`), ``_failed`` (None, then the ``OSError`` of the first failed write) and
    ``_last_ns`` (the last sample's log time [ns], -1 before the first) before using any method.
    Callers hold the recorder's lock around :meth:`_put` and :meth:`_finish_file`.
    """

    path: Path
    _stream: Any
    _failed: OSError | None
    _last_ns: int

    def _open_writer(self, chunk_size: int, metadata: dict[str, str]) -> None:
        """Start the writer (zstd chunks of ``chunk_size`` bytes) with the ``arm4dof`` metadata record, and the
        channels of :data:`TOPICS`; the message counts start at 0."""
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="arm4dof (mcap + mcap-protobuf-support)")
        self._writer.add_metadata("arm4dof", {str(k): str(v) for k, v in metadata.items()})
        self._channels: dict[str, int] = {}
        self._schema_ids: dict[str, int] = {}
        self._messages: dict[str, Any] = {}  # the last message of each topic, refilled by the next sample
        self.message_counts: dict[str, int] = {}
        self.message_count = self.flushed_message_count = 0
        self.last_flush_wall_s, self._dirty = time.time(), False
        for topic, cls in TOPICS.items():
            self._register(topic, cls)

    def _register(self, topic: str, cls: type) -> None:
        """A channel for ``topic`` of protobuf class ``cls`` (its schema registered once per class)."""
        name = cls.DESCRIPTOR.full_name
        if name not in self._schema_ids:
            self._schema_ids[name] = register_schema(self._writer, cls)
        schema_id = self._schema_ids[name]
        self._channels[topic] = self._writer.register_channel(topic, "protobuf", schema_id)
        self.message_counts[topic] = 0

    def _put(self, topic: str, msg: Any, t_ns: int) -> None:
        """Add ``msg`` to ``topic`` at log time ``t_ns`` [ns], kept as the topic's message to refill."""
        self._messages.setdefault(topic, msg)
        self._writer.add_message(self._channels[topic], log_time=t_ns, data=msg.SerializeToString(),
                                 publish_time=t_ns, sequence=self.message_counts[topic])
        self.message_counts[topic] += 1
        self.message_count += 1

    def _write_error(self) -> OutputFileError:
        """The failed write (:attr:`_failed`) as one error naming the file."""
        exc = self._failed
        return OutputFileError(f"cannot write MCAP file {self.path}: {exc.strerror or exc}; what reached the disk "
                               f"can be saved with 'arm4dof recover {self.path}'")

    def _finish_file(self, exc: BaseException | None) -> None:
        """The end record, summary and footer (unless a write failed before), then close the stream; a
        failed write is kept in :attr:`_failed`, and the stream (and its lock) is closed either way."""
        try:
            if self._failed is None:
                last_s = self._last_ns * 1e-9 if self._last_ns >= 0 else None
                self._writer.add_metadata(END_RECORD, run_ending(exc, last_s))
                self._writer.finish()
        except OSError as err:
            self._failed = err
        finally:
            try:
                self._stream.close()
            except OSError as err:
                self._failed = self._failed or err
