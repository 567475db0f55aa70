"""The source hash of a compiled kernel module: what ``setup.py`` builds into it and
:mod:`arm4dof.controllers.compiled` checks at import. No imports from the package: setup.py loads
this file by its path, before the package is built."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["SHARED_PXD", "source_sha256"]

#: The declarations every kernel module cimports (part of each module's hash).
SHARED_PXD = Path(__file__).resolve().parent / "_arrays.pxd"


def source_sha256(pyx: Path) -> str:
    """SHA-256 of a kernel module's sources: its .pyx, then :data:`SHARED_PXD`."""
    digest = hashlib.sha256()
    for path in (pyx, SHARED_PXD):
        digest.update(Path(path).read_bytes())
    return digest.hexdigest()
