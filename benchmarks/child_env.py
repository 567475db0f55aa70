"""The environment of the processes a benchmark times: bytecode cached, as on a user's machine.

Python writes each module's bytecode beside its source (``__pycache__``) on first import and reads it
afterwards; ``pip install`` does the same for the packages it installs. A host whose environment sets
``PYTHONDONTWRITEBYTECODE`` (this project's 2-core host does) never writes arm4dof's, so every timed process
would compile arm4dof's modules from source while mujoco's and numpy's come compiled from site-packages:
about 0.2 s more for the command line than for a raw process that imports only mujoco (measured on that host,
2026-12-17). The timed processes therefore run with that variable removed, after an untimed warm-up run that
writes the bytecode (into the checkouts' ``__pycache__`` folders, which git ignores).
"""

from __future__ import annotations

import os

def bytecode_note(written_by: str = "an untimed warm-up run") -> str:
    """What a benchmark prints about the bytecode of the processes it times, written by ``written_by``."""
    here = "set" if os.environ.get("PYTHONDONTWRITEBYTECODE") else "unset"
    return (f"timed processes: bytecode cached as Python does by default (PYTHONDONTWRITEBYTECODE removed from "
            f"their environment; it is {here} here), written by {written_by}")


def child_env(*pythonpath: str | None) -> dict[str, str]:
    """This process's environment for a timed child: ``PYTHONDONTWRITEBYTECODE`` removed and the given
    directories (None skipped) put first on ``PYTHONPATH``."""
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    path = [p for p in (*pythonpath, os.environ.get("PYTHONPATH")) if p]
    if path:
        env["PYTHONPATH"] = os.pathsep.join(path)
    return env
