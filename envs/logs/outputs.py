"""Output files that never destroy inputs: clash checks, and writing through a temporary file.

Two rules for every command that writes files:

* :func:`check_outputs` refuses, before anything is opened for writing, an output that is
  the same file as an input or as another output: the same path, a hard link or a symlink
  (existing files are compared by ``os.stat``'s ``(st_dev, st_ino)``, which follows
  symlinks; a file that does not exist yet by its resolved path).
* :class:`AtomicOutput` hands out a temporary file beside the output and renames it onto the
  output only when writing succeeded, so a failure or a kill never leaves a truncated or
  0-byte file under the output's name (and never touches an older file of that name).

The MCAP recorder is the one deliberate exception to the second rule: a run log is streamed
to its own name, flushed every wall second, so that a killed run's log is there to recover; it is
locked while it is written (:func:`~arm4dof.envs.logs.recorder_file.open_exclusive`), so a second
recorder of the same file is refused.
"""

from __future__ import annotations

import contextlib
import errno
import os
import secrets
from collections.abc import Iterable, Mapping
from pathlib import Path

from arm4dof.errors import OutputFileError, UsageError

__all__ = ["file_identity", "check_outputs", "check_writable", "check_output_dir", "AtomicOutput", "write_atomic"]


def file_identity(path: str | Path) -> tuple:
    """What makes two paths the same file: ``(st_dev, st_ino)`` of an existing file (through
    symlinks and hard links alike), else the resolved absolute path of the file to be."""
    try:
        st = os.stat(path)
    except OSError:
        try:
            return ("path", str(_resolve(path)))
        except OSError:  # a symlink loop: no file can be there
            return ("path", os.path.abspath(path))
    return ("inode", st.st_dev, st.st_ino)


def _resolve(path: str | Path) -> Path:
    """``path`` made absolute through its symlinks; a symlink loop raises the ``OSError`` ELOOP naming ``path``
    (``Path.resolve`` raises ``RuntimeError`` for one before Python 3.13)."""
    try:
        return Path(path).resolve()
    except RuntimeError:
        raise OSError(errno.ELOOP, os.strerror(errno.ELOOP), str(path)) from None


def _refuse_loop(name: str, path: Path) -> None:
    """Refuse a path that is, or lies under, a symlink loop (a -> b -> a): nothing can be read or written there."""
    try:
        os.stat(path)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise UsageError(f"{name} {path} goes through a symlink loop ({exc.strerror}): "
                             "give another path or fix the links") from None


def _flatten(named: Mapping[str, object]) -> list[tuple[str, Path]]:
    out = []
    for name, value in named.items():
        for path in value if isinstance(value, (list, tuple)) else [value]:
            if path is not None:
                out.append((name, Path(path)))
    return out


def check_regular(path: Path) -> None:
    """Refuse an input that is missing, a directory, or not a regular file (a FIFO, a device).

    Raises:
        McapFileError: Saying which.
    """
    from arm4dof.errors import McapFileError

    if path.is_file():
        return
    if not path.exists():
        raise McapFileError(f"no such file: {path}")
    raise McapFileError(f"{path} is {'a directory' if path.is_dir() else 'not a regular file'}, not a run log")


def _existing_ancestor(path: Path) -> Path:
    """``path`` if it exists, else its nearest ancestor that does (the current directory at worst)."""
    p = Path(os.path.abspath(path))
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _check_links(name: str, path: Path) -> None:
    """Nothing, or :class:`UsageError` when the output directory ``path`` (or the nearest part of it that is
    there) is a symlink to something missing, which no mkdir makes (a loop is refused before, by
    :func:`_refuse_loop`)."""
    p = Path(os.path.abspath(path))
    while not os.path.lexists(p) and p != p.parent:
        p = p.parent
    if p.is_symlink() and not p.exists():
        raise UsageError(f"{name} {path}{'' if p == Path(os.path.abspath(path)) else f': {p}'} is a symlink to "
                         f"{os.readlink(p)}, which does not exist: create it or give another directory")


def check_outputs(outputs: Mapping[str, object], inputs: Mapping[str, object] | None = None, *,
                  directories: Mapping[str, object] | None = None) -> None:
    """Refuse outputs that are the same file as an input or as another output, or an existing directory;
    and output directories that are, or would lie inside, something that is not a directory.

    Args:
        outputs: What each output is called in messages (e.g. ``"--video"``) -> a path, a list
            of paths, or None (not written).
        inputs: The same for the files read.
        directories: The same for output directories (e.g. ``"--out"``), existing or to be created.

    Raises:
        UsageError: Naming the option, the path and what is wrong with it (a symlink loop too).
    """
    for name, path in _flatten(directories or {}) + _flatten(inputs or {}) + _flatten(outputs):
        _refuse_loop(name, path)
    for name, path in _flatten(directories or {}):
        _check_links(name, path)
        found = _existing_ancestor(path)
        if not found.is_dir():
            what = "" if found == Path(os.path.abspath(path)) else f" inside {found}, which"
            raise UsageError(f"{name} {path}{what} is a file, not a directory: give a directory")
    seen: dict[tuple, tuple[str, Path]] = {}
    for role, name, path in [("input", n, p) for n, p in _flatten(inputs or {})] + \
                            [("output", n, p) for n, p in _flatten(outputs)]:
        if role == "output" and Path(path).is_dir():
            raise UsageError(f"{name} {path} is a directory: give a file name")
        key = file_identity(path)
        if key in seen and role == "output":
            other_name, other = seen[key]
            raise UsageError(f"{name} {path} is the same file as {other_name} {other}; "
                             "writing it would overwrite the other: choose another path")
        seen.setdefault(key, (name, path))


def _temp_beside(final: Path) -> Path:
    """Create (exclusively, with the usual permissions) a new empty hidden file beside ``final``,
    keeping its suffix so that tools choosing a format by the extension still see it."""
    while True:
        tmp = final.with_name(f".{final.name}.{secrets.token_hex(4)}.partial{final.suffix}")
        try:
            with open(tmp, "xb"):
                return tmp
        except FileExistsError:
            continue


def stale_partials(directory: str | Path, of: Iterable[str] | None = None) -> list[Path]:
    """The temporary files of :class:`AtomicOutput` that a killed writer left in ``directory``; with ``of``,
    only those of outputs with these file names (``.<name>.<hex>.partial<suffix>``, as :func:`_temp_beside`
    names them)."""
    d = Path(directory)
    found = sorted(p for p in d.glob(".*.partial*") if p.is_file()) if d.is_dir() else []
    if of is None:
        return found
    names = set(of)
    return [p for p in found if p.name[1:].split(".partial", 1)[0].rsplit(".", 1)[0] in names]


def check_writable(path: str | Path, what: str = "file", *, directory: bool = False) -> None:
    """Fail now, without creating ``path``, if a file cannot be created beside it; with ``directory``, if
    ``path`` cannot be a directory that takes files (one is created in it, or in its nearest existing
    ancestor when it does not exist yet, and removed; :func:`check_outputs` refuses a file there).

    Raises:
        OutputFileError: Naming the path and why (an ``OSError``).
    """
    try:
        final = _resolve(path)
        if directory:
            final = _existing_ancestor(final) / ".arm4dof-check"
        _temp_beside(final).unlink()
    except OSError as exc:
        raise OutputFileError(f"cannot write {what} {path}: {exc.strerror or exc}") from exc


def check_output_dir(out: str | Path, name: str = "--out") -> None:
    """Fail now, creating nothing, unless ``out`` can be an output directory: not a file nor inside one
    (:func:`check_outputs`, a usage error) and writable (:func:`check_writable`, an ``OSError``); ``name``
    is what messages call it."""
    check_outputs({}, directories={name: out})
    check_writable(out, f"{name} directory", directory=True)


class AtomicOutput:
    """A temporary file beside ``path`` that becomes ``path`` only on :meth:`commit`.

    The temporary file (``tmp``, created empty now) lies in the directory of the resolved
    ``path``, so a symlinked output keeps its link and its target is replaced. As a context
    manager it yields ``tmp`` and commits when the block ends normally, discards when it
    raises (any exception, KeyboardInterrupt included); an OSError that names no file (a full disk's
    ENOSPC from a write) is raised again naming ``path``.

    Raises:
        OSError: If no file can be created there (naming ``what`` and ``path``).
        UsageError: If ``path`` exists and is not a regular file (a FIFO or a device such as /dev/null:
            the rename would replace the node with a regular file).
    """

    def __init__(self, path: str | Path, what: str = "file") -> None:
        self.path, self.final = Path(path), _resolve(path)
        if self.final.exists() and not self.final.is_file() and not self.final.is_dir():
            raise UsageError(f"the {what} {path} exists and is not a regular file (a FIFO or a device); it is "
                             "written by renaming a finished file onto it, which would replace it: give a file path")
        try:
            self.tmp = _temp_beside(self.final)
        except OSError as exc:
            raise OSError(f"cannot write {what} {path}: {exc.strerror or exc}") from exc

    def commit(self) -> None:
        """Flush the temporary file to disk and rename it onto the output (discarding it on failure; an
        OSError that names no file, a full disk's, is raised again naming the output)."""
        try:
            with open(self.tmp, "rb+") as fh:
                os.fsync(fh.fileno())
            os.replace(self.tmp, self.final)
        except BaseException as exc:
            self.discard()
            _raise_naming(exc, self.path)
            raise

    def discard(self) -> None:
        """Delete the temporary file; the output is left as it was."""
        with contextlib.suppress(OSError):
            self.tmp.unlink()

    def __enter__(self) -> Path:
        return self.tmp

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is None:
            self.commit()
            return
        self.discard()
        _raise_naming(exc, self.path)


def _raise_naming(exc: BaseException, path: Path) -> None:
    """Raise an OSError that names no file (ENOSPC from a write, say) again, naming the output ``path``."""
    if isinstance(exc, OSError) and exc.filename is None and exc.errno is not None:
        raise OSError(exc.errno, exc.strerror or str(exc), str(path)) from exc


def write_atomic(path: str | Path, data: str | bytes, what: str = "file") -> None:
    """Write ``data`` (text as UTF-8) to ``path`` through an :class:`AtomicOutput`."""
    with AtomicOutput(path, what) as tmp:
        tmp.write_bytes(data.encode() if isinstance(data, str) else data)
