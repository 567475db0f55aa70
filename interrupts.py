"""SIGINT and SIGTERM as one ``Interrupted`` exception, never taken for a failed run.

* :func:`interrupts_raised` installs handlers that raise :class:`~arm4dof.errors.Interrupted` in the
  main thread. The compiled kernels run no Python while they work, so a signal's handler runs
  between two calls, never inside one;
* :func:`reraise_interrupt` is for ``except Exception`` blocks that isolate failures (a campaign's
  failing runs): it re-raises an interrupt that another exception wraps (a ``SystemError`` from C
  code that called back into Python when the handler raised, or an exception chained to it).

This module imports nothing heavy, so the command line can install the handlers first thing.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType

from .errors import Interrupted

__all__ = ["interrupt_cause", "interrupts_raised", "received_signal", "reraise_interrupt"]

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


#: The last signal a handler of :func:`interrupts_raised` received (None: none yet).
_received: list[int | None] = [None]


def received_signal() -> int | None:
    """The number of the last signal that a handler of :func:`interrupts_raised` turned into ``Interrupted``,
    or None: what a bare ``KeyboardInterrupt`` stands for when a library (Ray's ``ray.wait``) caught the
    ``Interrupted`` and raised a ``KeyboardInterrupt`` of its own."""
    return _received[0]


class _Handler:
    """Raise ``Interrupted`` for the signal (and note it, :func:`received_signal`)."""

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        _received[0] = int(signum)
        raise Interrupted(signum)


@contextlib.contextmanager
def interrupts_raised() -> Iterator[None]:
    """While the block runs (main thread only), SIGTERM and SIGINT raise ``Interrupted``; a
    SIGINT that was ignored when the block began (a background job's) stays ignored."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    handler, _received[0] = _Handler(), None  # a signal of an earlier block is not this one's
    chosen = [signal.SIGTERM]
    if signal.getsignal(signal.SIGINT) is not signal.SIG_IGN:
        chosen.append(signal.SIGINT)
    previous = {s: signal.signal(s, handler) for s in chosen}
    try:
        yield
    finally:
        for s, old in previous.items():
            signal.signal(s, old)
