"""SIGINT and SIGTERM as one ``Interrupted`` exception, never lost inside a kernel call.

A numba kernel call runs a little of numba's Python while it boxes its results; an exception
that a signal handler raises there comes out of the call as a ``SystemError``, which code that
isolates failures (a campaign's failing runs) would take for a failed run and carry on. So:

* :func:`interrupts_raised` installs handlers that raise :class:`~arm4dof.errors.Interrupted`,
  except while numba's code is on the main thread's stack (a kernel call's boxing, or a first
  compilation, see :func:`in_numba`), where they defer it and try again every :data:`RETRY_S`
  with a ``SIGALRM`` timer until the main thread is out of it. A signal during a fresh clone's
  compilation therefore takes effect at a pause between two kernels' compilations, seconds
  later rather than at once;
* :func:`reraise_interrupt` is for ``except Exception`` blocks: it re-raises an interrupt that a
  ``SystemError`` wraps (from a handler that does not defer, such as Python's default SIGINT one).

This module imports nothing heavy, so the command line can install the handlers first thing.
"""

from __future__ import annotations

import contextlib
import importlib.util
import signal
import threading
from collections.abc import Iterator
from pathlib import Path
from types import FrameType

from .errors import Interrupted

__all__ = ["RETRY_S", "in_numba", "interrupt_cause", "interrupts_raised", "reraise_interrupt"]

#: Interval of the retries of a deferred interrupt [s].
RETRY_S = 0.0005


def _package_dir(name: str) -> str | None:
    spec = importlib.util.find_spec(name)
    return str(Path(spec.origin).resolve().parent) if spec is not None and spec.origin else None


_NUMBA_DIR = _package_dir("numba")
#: numba's folder and llvmlite's: code in which a raised interrupt is unsafe (see :func:`in_numba`).
_COMPILER_DIRS = tuple(d for d in (_NUMBA_DIR, _package_dir("llvmlite")) if d is not None)


def in_numba(frame: FrameType | None) -> bool:
    """Whether ``frame`` (a signal handler's) or any frame below it on the stack is numba's or
    llvmlite's own Python code.

    There an exception raised by the handler would come out of a kernel call as a
    ``SystemError``, or, during a first compilation, unwind numba's compiler half-way (a later
    call then fails with "no compiled object yet") or be caught by it and lost. A compilation
    calls into the standard library and llvmlite, so the frame that the signal interrupts is often
    not numba's own: the whole stack is looked at.
    """
    while frame is not None:
        if frame.f_code.co_filename.startswith(_COMPILER_DIRS):
            return True
        frame = getattr(frame, "f_back", None)
    return False


def interrupt_cause(exc: BaseException) -> KeyboardInterrupt | None:
    """The ``KeyboardInterrupt`` that ``exc`` is or wraps (as cause or context), if any."""
    seen: set[int] = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return exc
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return None


def reraise_interrupt(exc: BaseException) -> None:
    """Raise the interrupt that ``exc`` wraps, if it wraps one (see :func:`interrupt_cause`)."""
    cause = interrupt_cause(exc)
    if cause is not None and cause is not exc:
        raise cause from None


class _Handler:
    """Raise ``Interrupted`` for a signal now, or, inside numba, at the first retry outside it."""

    def __init__(self) -> None:
        self.pending = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        if signum != signal.SIGALRM:
            self.pending = signum
        if not self.pending:
            return
        if in_numba(frame):
            signal.setitimer(signal.ITIMER_REAL, RETRY_S)
            return
        pending, self.pending = self.pending, 0
        raise Interrupted(pending)


@contextlib.contextmanager
def interrupts_raised() -> Iterator[None]:
    """While the block runs (main thread only), SIGTERM and SIGINT raise ``Interrupted``; a
    SIGINT that was ignored when the block began (a background job's) stays ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler = _Handler()
    chosen = [signal.SIGTERM, signal.SIGALRM]
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        chosen.append(signal.SIGINT)
    previous = {s: signal.signal(s, handler) for s in chosen}
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        for s, old in previous.items():
            signal.signal(s, old)
