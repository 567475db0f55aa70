"""The campaign's output directory: one campaign at a time.

**Lock.** :class:`OutputLock` takes an exclusive ``flock`` on ``<out>/.lock`` for as long as a
campaign runs in ``<out>``, and writes its PID into the file. The kernel drops the lock when
the holder's last descriptor closes, so a killed campaign never leaves the directory locked;
worker processes forked from the holder close their copy at once (:func:`os.register_at_fork`),
so the lock is the campaign's own and ends with it. A second campaign on a locked directory
fails at once with :class:`OutputDirBusy`, which names the holder's PID. Without ``fcntl``
(Windows) there is no lock.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Any

from arm4dof.errors import OutputDirError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = ["LOCK_NAME", "OutputDirBusy", "OutputLock"]

#: The lock file inside the output directory.
LOCK_NAME = ".lock"

#: Descriptors of the locks this process holds; a forked child closes its copies.
_HELD: set[int] = set()


def _close_held_in_child() -> None:
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_held_in_child)


class OutputDirBusy(OutputDirError):
    """Another live campaign holds the output directory's lock; the message names its PID."""


class OutputLock:
    """An exclusive advisory lock on ``out`` (created if missing), as a context manager.

    Raises:
        OutputDirBusy: On entry, if another process holds the lock (not waiting for it).
        OSError: If the lock file cannot be created.
    """

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.path = self.out / LOCK_NAME
        self._fd: int | None = None

    def __enter__(self) -> "OutputLock":
        if fcntl is None:  # pragma: no cover - Windows
            return self
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise OutputDirBusy(f"{self.out} is in use by another campaign (PID {holder}, lock {self.path}); "
                                "wait for it to end or choose another --out") from None
        except BaseException:
            os.close(fd)
            raise
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._fd = fd
        _HELD.add(fd)
        return self

    def __exit__(self, *exc: Any) -> None:
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        _HELD.discard(fd)
        with contextlib.suppress(OSError):
            os.ftruncate(fd, 0)
        os.close(fd)  # releases the lock
