"""Compile the kernels a command needs in a second process while the command runs (fresh clone only).

On a fresh clone numba compiles each kernel the first time a process calls it, one after
another, and caches it (:mod:`~arm4dof.controllers.jit`). :func:`background` starts, when a
kernel that the named criteria need is missing from that cache, one helper process that
compiles them in the reverse of the order a run first calls them, each with the one signature
a run uses (the manifest ``kernels.json`` beside this file). The run compiles from the front,
the helper from the back; each loads from numba's cache whatever the other has written by
then (numba writes an entry atomically and reads the index at each load), so on two free
cores they meet about halfway. On a busy machine (no CPU free by the load average) no helper
is started: it would only compete with the run. Nothing changes in what is computed: the helper only fills the cache
the run would have filled, and a kernel it has not reached yet the run compiles itself.

The manifest is the first-call order and the argument types of one cold run of each
criterion (``python -m arm4dof.experiments.kernel_manifest`` writes it); ``tests/test_precompile.py``
checks that it still names every kernel a run compiles, with the signature it uses.
"""

from __future__ import annotations

import contextlib
import importlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any, Iterator, Sequence

import numpy as np

MANIFEST = Path(__file__).with_name("kernels.json")
#: In the environment: 0 starts no helper process, 1 starts it whatever the load; unset, only when a CPU is free.
SWITCH = "ARM4DOF_PRECOMPILE"
_SCALARS = {"float64": 0.0, "int64": 0, "bool": False}


def argument_spec(ty) -> list[Any]:
    """A JSON description of one numba argument type, from which :func:`sample` rebuilds a value."""
    from numba.core import types
    from numba.np.numpy_support import as_dtype
    if isinstance(ty, types.Array):
        dtype = as_dtype(ty.dtype)
        descr = [list(field) for field in dtype.descr] if dtype.fields else dtype.str
        return ["array", descr, bool(dtype.isalignedstruct), ty.ndim, ty.layout, not ty.mutable]
    if isinstance(ty, types.NamedUniTuple):
        cls = ty.instance_class
        return ["namedtuple", cls.__module__, cls.__qualname__, ty.count, str(ty.dtype)]
    if str(ty) in _SCALARS:
        return ["scalar", str(ty)]
    raise TypeError(f"no argument spec for numba type {ty}")


def sample(spec: list[Any]) -> Any:
    """A value of the numba type :func:`argument_spec` described (contents zero)."""
    kind = spec[0]
    if kind == "array":
        descr, aligned, ndim, layout, readonly = spec[1:]
        dtype = np.dtype([tuple(f) for f in descr] if isinstance(descr, list) else descr, align=aligned)
        if layout == "A":  # every second element of a (3, ...) block: contiguous neither way
            value = np.zeros((3,) * ndim, dtype=dtype)[(slice(None, None, 2),) * ndim]
        else:
            value = np.zeros((1,) * ndim, dtype=dtype, order=layout)
        value.setflags(write=not readonly)
        return value
    if kind == "namedtuple":
        cls = getattr(importlib.import_module(spec[1]), spec[2])
        return cls(*([_SCALARS[spec[4]]] * spec[3]))
    return _SCALARS[spec[1]]


def load_manifest() -> dict[str, list[list[Any]]]:
    """``{criterion: [[module, kernel, [argument specs]], ...]}`` in first-call order (empty if unreadable).

    The file holds each kernel once (``"kernels"``: ``"module:kernel"`` -> its argument specs) and each
    criterion's first-call order of them (``"order"``)."""
    try:
        data = json.loads(MANIFEST.read_text())
        return {name: [[*key.split(":"), data["kernels"][key]] for key in keys] for name, keys in data["order"].items()}
    except (OSError, ValueError, KeyError, TypeError):
        return {}


def write_manifest(manifest: dict[str, list[list[Any]]]) -> None:
    """Write :func:`load_manifest`'s mapping to :data:`MANIFEST`, one kernel a line."""
    kernels = {f"{m}:{k}": spec for entries in manifest.values() for m, k, spec in entries}
    order = {name: [f"{m}:{k}" for m, k, _ in entries] for name, entries in manifest.items()}
    lines = ",\n".join(f"  {json.dumps(key)}: {json.dumps(spec)}" for key, spec in kernels.items())
    MANIFEST.write_text('{"kernels": {\n' + lines + '\n },\n "order": ' + json.dumps(order, indent=1) + "}\n")


def needed(criteria: Sequence[str]) -> list[list[Any]]:
    """The manifest's kernels of ``criteria``, each once, in the order a run of them first calls them."""
    manifest, seen, out = load_manifest(), set(), []
    for name in criteria:
        for entry in manifest.get(name, []):
            key = json.dumps(entry)
            if key not in seen:
                seen.add(key)
                out.append(entry)
    return out


def _dispatcher(entry: list[Any]):
    """The numba dispatcher a manifest entry names."""
    return getattr(importlib.import_module(entry[0]), entry[1])


def is_cached(entry: list[Any]) -> bool:
    """Whether numba's cache holds this kernel's index file (not a proof that the signature is in it)."""
    try:
        return os.path.exists(_dispatcher(entry)._cache._cache_file._index_path)
    except Exception:  # a numba without these internals: say cached, so that nothing is started
        return True


def compile_entries(entries: list[list[Any]]) -> None:
    """Compile (or load from the cache) each entry with its signature, in the given order."""
    import numba
    for entry in entries:
        _dispatcher(entry).compile(tuple(numba.typeof(sample(spec)) for spec in entry[2]))


def core_free() -> bool:
    """Whether the 1-minute load average leaves a CPU free: without one the helper's compiles only compete
    with the run's (measured: the first run slower by 2-4 s at a load of 4 on 2 CPUs)."""
    try:
        return os.getloadavg()[0] <= (os.cpu_count() or 1) - 1
    except OSError:  # no load average on this platform
        return False


@contextlib.contextmanager
def background(criteria: Sequence[str]) -> Iterator[subprocess.Popen | None]:
    """Within the block, a helper process compiles the kernels of ``criteria`` from the back of their
    first-call order when any of them is not cached yet and a CPU is free (:func:`core_free`), or whatever
    the load with :data:`SWITCH` at 1 (never at 0); on leaving, it is stopped (SIGINT: numba removes
    a half-written entry). Yields the process, or None when nothing needed compiling."""
    switch = os.environ.get(SWITCH, "")
    entries = [] if switch == "0" else needed(criteria)
    proc = None
    if entries and (switch == "1" or core_free()) and not all(is_cached(e) for e in entries):
        proc = subprocess.Popen([sys.executable, "-m", "arm4dof.controllers.precompile", *criteria],
                                stdin=subprocess.DEVNULL, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        yield proc
    finally:
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGINT)
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()


def _main(argv: list[str]) -> int:
    """Compile the kernels of the criteria named, from the back (the helper of :func:`background`)."""
    try:
        os.nice(5)  # the run itself comes first
        compile_entries(needed(argv)[::-1])
    except KeyboardInterrupt:
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(_main(sys.argv[1:]))
