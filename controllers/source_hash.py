"""The source hash of a compiled kernel module: what ``setup.py`` builds into it and
:mod:`arm4dof.controllers.compiled` checks at import. No imports from the package: setup.py loads
this file by its path, before the package is built."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["SETUP_PY", "SHARED_PXD", "source_sha256"]

#: The declarations kernel modules cimport (``controllers/*.pxd``, sorted): part of every module's hash.
SHARED_PXD = tuple(sorted(Path(__file__).resolve().parent.glob("*.pxd")))
#: The build script, whose compiler directives shape the machine code (part of each module's hash).
SETUP_PY = Path(__file__).resolve().parent.parent / "setup.py"


def source_sha256(pyx: Path) -> str:
    """SHA-256 of a kernel module's sources: its .pyx, then each of :data:`SHARED_PXD` and :data:`SETUP_PY`."""
    digest = hashlib.sha256()
    for path in (pyx, *SHARED_PXD, SETUP_PY):
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()
