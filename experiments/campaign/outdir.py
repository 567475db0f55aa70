"""The campaign's output directory: one campaign at a time, and MCAP logs that appear whole.

**Lock.** :class:`OutputLock` takes an exclusive ``flock`` on ``<out>/.lock`` for as long as a
campaign runs in ``<out>``, and writes its PID into the file. The kernel drops the lock when
the holder's last descriptor closes, so a killed campaign never leaves the directory locked;
worker processes forked from the holder close their copy at once (:func:`os.register_at_fork`),
so the lock is the campaign's own and ends with it. A second campaign on a locked directory
fails at once with :class:`OutputDirBusy`, which names the holder's PID. Without ``fcntl``
(Windows) there is no lock.

**Logs.** A chunk's runner writes its MCAP logs into a staging directory ``<mcap>/.tmp-*``
(:func:`staged_logs`); when the chunk has finished, :func:`publish_logs` moves each complete
log to ``<mcap>/<run_id>.mcap`` with :func:`os.replace`. A log under its final name was thus
closed by the one process that wrote it; a killed chunk leaves only staging directories,
which the next campaign in the directory removes (:func:`remove_stale_logs`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from arm4dof.envs.logs.outputs import check_output_dir
from arm4dof.errors import OutputDirError

try:
    import fcntl
except ImportError:  # pragma: no cover - Windows
    fcntl = None

__all__ = ["LOCK_NAME", "OutputDirBusy", "OutputLock", "check_outside_campaigns", "staged_logs", "publish_logs",
           "remove_stale_logs"]

#: The lock file inside the output directory.
LOCK_NAME = ".lock"

#: Prefix of the staging directories of MCAP logs.
_STAGING = ".tmp-"

#: Descriptors of the locks this process holds; a forked child closes its copies.
_HELD: set[int] = set()


def _close_held_in_child() -> None:
    for fd in list(_HELD):
        with contextlib.suppress(OSError):
            os.close(fd)
    _HELD.clear()


if hasattr(os, "register_at_fork"):
    os.register_at_fork(after_in_child=_close_held_in_child)


#: The subdirectories of a campaign's directory that its own files fill: another campaign's --out never lies in them.
_OWN_SUBDIRS = ("runs", "mcap")


def check_outside_campaigns(out: str | Path) -> None:
    """Nothing, or :class:`~arm4dof.errors.OutputDirError` when ``out`` lies in the ``runs/`` or ``mcap/`` of another
    campaign's directory (one holding a ``spec.toml`` and a :data:`LOCK_NAME`), or when ``out``'s own ``runs/`` or
    ``mcap/`` holds such a directory at any depth: the files of one would be mixed into the other's dataset (a
    Parquet reader of ``runs/`` reads subdirectories too) or logs."""
    path = Path(out).resolve()
    for inner, parent in zip((path, *path.parents), path.parents):
        if inner.name in _OWN_SUBDIRS and _is_campaign(parent):
            raise OutputDirError(f"--out {out} is inside {inner}, the {inner.name}/ of the campaign in {parent}: "
                                 "choose a directory outside it")
    for sub in _OWN_SUBDIRS:  # the other way round: a campaign already in out's runs/ or mcap/, at any depth
        for found, _, _ in os.walk(path / sub):
            if _is_campaign(Path(found)):
                raise OutputDirError(f"--out {out} has the campaign in {found} inside its {sub}/, whose files "
                                     f"would be mixed with its own: move that campaign out or choose another --out")


def _is_campaign(path: Path) -> bool:
    """Whether ``path`` is a campaign's directory: it holds a ``spec.toml`` and a :data:`LOCK_NAME`."""
    return (path / "spec.toml").is_file() and (path / LOCK_NAME).is_file()


class OutputDirBusy(OutputDirError):
    """Another live campaign holds the output directory's lock; the message names its PID."""


class OutputLock:
    """An exclusive advisory lock on ``out`` (created if missing), as a context manager.

    Raises:
        OutputDirBusy: On entry, if another process holds the lock (not waiting for it).
        UsageError: On entry, if ``out`` is a file or lies inside one (naming ``--out``).
        OSError: If ``out`` or the lock file cannot be created (naming ``--out`` and why).
    """

    def __init__(self, out: str | Path) -> None:
        self.out = Path(out)
        self.path = self.out / LOCK_NAME
        self._fd: int | None = None

    def __enter__(self) -> "OutputLock":
        check_output_dir(self.out)  # a file there: a usage error; /proc/x: an OSError, both naming --out
        if fcntl is None:  # pragma: no cover - Windows
            return self
        self.out.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
            os.close(fd)
            raise OutputDirBusy(f"{self.out} is in use by another arm4dof process (PID {holder}, lock {self.path}); "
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


@contextlib.contextmanager
def staged_logs(mcap_dir: str | None, *, logged: bool = True) -> Iterator[str | None]:
    """A fresh staging directory in ``mcap_dir`` for one chunk's logs, removed with what is left in it.

    Yields ``mcap_dir`` itself when it is ``None`` or no run of the chunk is ``logged``.
    """
    if mcap_dir is None or not logged:
        yield mcap_dir
        return
    Path(mcap_dir).mkdir(parents=True, exist_ok=True)
    staging = tempfile.mkdtemp(prefix=f"{_STAGING}{os.getpid()}-", dir=mcap_dir)
    try:
        yield staging
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def _fsync(path: str | Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def publish_logs(rows: list[dict[str, Any]], staging: str | None, mcap_dir: str | None) -> None:
    """Move the logs that ``rows`` name from ``staging`` to ``mcap_dir`` and point the rows at them.

    Each log is flushed to disk, then renamed over any older log of its run; a row whose
    ``mcap_file`` is not in ``staging`` is left alone.
    """
    if staging is None or staging == mcap_dir:
        return
    moved = False
    for row in rows:
        src = row.get("mcap_file")
        if src is None or Path(src).resolve().parent != Path(staging).resolve():
            continue
        dest = Path(mcap_dir) / Path(src).name
        _fsync(src)
        os.replace(src, dest)
        row["mcap_file"], moved = str(dest), True
    if moved and os.name == "posix":
        _fsync(mcap_dir)  # the renames themselves


def remove_stale_logs(mcap_dir: str | Path) -> int:
    """Delete the staging directories that killed chunks left in ``mcap_dir``; return how many."""
    root = Path(mcap_dir)
    stale = [p for p in root.glob(f"{_STAGING}*") if p.is_dir()] if root.is_dir() else []
    for path in stale:
        shutil.rmtree(path, ignore_errors=True)
    return len(stale)
