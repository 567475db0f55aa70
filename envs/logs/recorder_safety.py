"""The crash safety of a recording: signals turned into an exception between writes, and shared flushing.

:class:`~arm4dof.envs.logs.recorder.Recorder` takes :class:`SignalDeferral`'s methods: while it
records from the main thread, a SIGTERM or SIGINT raises :class:`RecordingInterrupted` (a
``KeyboardInterrupt``) at once when no write is under way, and otherwise right after the write,
so the MCAP writer is never unwound mid-record and the ``with`` block can close the file properly.
Once one interrupt is on its way out, later signals wait for ``close()``, which restores the
handlers this replaced.

A recorder made with ``flush_in_background=False`` leaves its flushing to its owner: a
:class:`Flusher` calls the ``flush()`` of many such recorders from one thread, at least every
``interval_s`` of wall time while its ``with`` block runs (a campaign's many logs cost one
thread, not one each). A flush never raises: a failed write is raised by the recorder's next write.
"""

from __future__ import annotations

import signal
import threading
from typing import Any, Protocol

from arm4dof.envs.logs.camera_images import check_range

__all__ = ["Flushable", "Flusher", "RecordingInterrupted", "SignalDeferral"]


class RecordingInterrupted(KeyboardInterrupt):
    """SIGTERM or SIGINT arrived while recording; the file was closed properly."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"interrupted by {signal.Signals(signum).name}")
        self.signum = signum

    def __reduce__(self):  # rebuilt from its signal, so that it crosses a process pool intact
        return type(self), (self.signum,)


class SignalDeferral:
    """The signal handling of a recorder, which sets these attributes before using any method:

    ``_busy`` (a write is under way: a signal waits), ``_pending`` (the signal number that waits, 0 for
    none), ``_raised`` (an interrupt was raised already) and ``_old_handlers`` (signal number to the
    handler replaced, empty at first).
    """

    _busy: bool
    _pending: int
    _raised: bool
    _old_handlers: dict[int, Any]

    def _install_signals(self) -> None:
        """Handle SIGTERM and SIGINT (main thread only), each old handler recorded before its
        replacement is installed, so that :meth:`_restore_signals` restores every one it replaced."""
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

    def _raise_pending(self) -> None:
        """Raise the signal that waited, if one did, as :class:`RecordingInterrupted`."""
        if self._pending:
            signum, self._pending, self._raised = self._pending, 0, True
            raise RecordingInterrupted(signum)

    def _restore_signals(self) -> None:
        """Put back every handler :meth:`_install_signals` replaced."""
        for signum, handler in self._old_handlers.items():
            signal.signal(signum, handler)


class Flushable(Protocol):
    """What a :class:`Flusher` flushes: a :class:`~arm4dof.envs.logs.recorder.Recorder` (typed by its one
    method, so that this module needs no import of the recorder, which imports it)."""

    def flush(self) -> None: ...


class Flusher:
    """One background thread that flushes many recorders (made with ``flush_in_background=False``)
    at least every ``interval_s`` of wall time; a context manager."""

    def __init__(self, recorders: list[Flushable], interval_s: float = 1.0) -> None:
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
