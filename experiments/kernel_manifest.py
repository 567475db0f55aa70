"""Write ``controllers/kernels.json``, the manifest of :mod:`arm4dof.controllers.precompile`.

    python -m arm4dof.experiments.kernel_manifest

For each criterion, a child process with an empty numba cache (``NUMBA_CACHE_DIR``, a new
directory) runs the reach of ``arm4dof run`` for two steps and records every arm4dof kernel numba compiles,
in the order the run first calls them, with its argument types. Run it after a change to a
kernel's arguments; ``tests/test_precompile.py`` fails until the manifest matches the runs.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tempfile
from typing import Any

from arm4dof.controllers import CONTROLLERS, precompile


def capture(criterion: str) -> list[list[Any]]:
    """``[[module, kernel, [argument specs]], ...]`` a 2-step reach of ``criterion`` compiles,
    in first-call order (in a process whose numba cache is empty)."""
    from numba.core import event

    from arm4dof.experiments.reach import run_reach
    order: list[list[Any]] = []

    class _Listener(event.Listener):
        def on_start(self, ev):
            func = ev.data["dispatcher"].py_func
            if func.__module__.startswith("arm4dof."):
                order.append([func.__module__, func.__name__, [precompile.argument_spec(t) for t in ev.data["args"]]])

        def on_end(self, ev):
            pass

    with event.install_listener("numba:compile", _Listener()):
        run_reach(criterion, duration_s=0.002)  # what ``arm4dof run`` runs
    return order


def main(argv: list[str]) -> int:
    """``--capture NAME``: print one criterion's capture as JSON (the child); else write the manifest."""
    if argv[:1] == ["--capture"]:
        print(json.dumps(capture(argv[1])))
        return 0
    manifest = {}
    for name in CONTROLLERS:
        with tempfile.TemporaryDirectory() as cache:
            out = subprocess.run([sys.executable, "-m", "arm4dof.experiments.kernel_manifest", "--capture", name],
                                 env={**os.environ, "NUMBA_CACHE_DIR": cache, precompile.SWITCH: "0"},
                                 check=True, capture_output=True, text=True).stdout
        manifest[name] = json.loads(out.splitlines()[-1])
    precompile.write_manifest(manifest)
    print(f"wrote {precompile.MANIFEST}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
