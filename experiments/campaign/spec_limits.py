"""What a campaign spec may ask for, checked before anything is expanded or run.

* **Size.** A spec expands to at most :data:`MAX_RUNS` runs over all its controllers together,
  counted with exact integers from the axes' lengths (a ``{count}`` seed range is never listed).
* **Name.** ``campaign.name`` names the output directory: one file name, never a path.
* **Memory.** One worker holds one chunk at a time: its runs (a Batch member, state and
  controller buffers each) and the open MCAP logs of its logged runs, whose writers keep an index
  that grows with every logged step. :func:`check_memory` estimates that peak from the expanded
  runs and refuses a spec whose estimate exceeds the machine's memory, giving the estimate.

The per-run figures were measured on the shipped arm (``run_chunk`` of 64 to 2048 runs: 156 kB
per run; a 64 kB-chunk MCAP log: 12 bytes per logged step) and are rounded up here.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Sequence

from arm4dof.errors import SpecError, UsageError

from .runspec import RunSpec

__all__ = ["MAX_RUNS", "INT64_MAX", "RUN_BYTES", "LOG_BYTES_PER_STEP", "BASE_BYTES", "MAX_LOGGED_PER_CHUNK",
           "check_name", "check_size", "memory_budget_bytes", "estimate_memory", "check_memory", "most_workers", "check_workers"]

#: Most runs one spec may expand to, over all its controllers.
MAX_RUNS = 1_000_000
#: Largest seed: the dataset stores seeds as int64.
INT64_MAX = 2**63 - 1
#: Memory of one run of a chunk [bytes] (measured 156 kB).
RUN_BYTES = 200_000
#: Memory an open MCAP log keeps per logged step [bytes] (measured 12 bytes: the writer's chunk index).
LOG_BYTES_PER_STEP = 16
#: A worker's memory before its first chunk [bytes]: interpreter, numpy, MuJoCo, the compiled kernels, the reference table.
BASE_BYTES = 300_000_000
#: Most logged runs in one chunk (each keeps an MCAP file open while the chunk steps): the driver's chunking
#: and the memory estimate both read it here, where reading a spec does not import the driver (pyarrow).
MAX_LOGGED_PER_CHUNK = 64
#: Longest campaign name [bytes of UTF-8]: a file name of 255 bytes, less room for suffixes.
MAX_NAME_BYTES = 200


def check_name(name: object) -> str:
    """``campaign.name`` as given, or :class:`SpecError` unless it is one plain file name: not empty,
    not ``.`` or ``..``, without a path separator or a control character (NUL, newline, ...), and at
    most :data:`MAX_NAME_BYTES` bytes of UTF-8 (file systems refuse longer names)."""
    bad = not isinstance(name, str) or not name.strip() or name in (".", "..")
    if not bad:
        bad = any(c in "/\\" or ord(c) < 32 or ord(c) == 127 for c in name)
    if bad:
        raise SpecError(f"campaign.name must be a file name (not '.' or '..', no '/', '\\', NUL, newline or "
                        f"other control character), got {name!r}")
    if len(name.encode("utf-8")) > MAX_NAME_BYTES:
        raise SpecError(f"campaign.name must be at most {MAX_NAME_BYTES} bytes, got {len(name.encode('utf-8'))}")
    return name


def check_size(counts: dict[str, int]) -> int:
    """The total of ``counts`` (runs per controller, exact integers), or :class:`SpecError` naming each
    controller's count when it exceeds :data:`MAX_RUNS`."""
    total = sum(counts.values())
    if total > MAX_RUNS:
        each = ", ".join(f"{name} {n}" for name, n in counts.items())
        raise SpecError(f"the spec expands to {total} runs ({each}); at most {MAX_RUNS} allowed")
    return total


def product(lengths: Iterable[int]) -> int:
    """The exact product of axis lengths (no overflow: Python integers)."""
    return math.prod(lengths)


def memory_budget_bytes() -> int:
    """This machine's physical memory [bytes] (8 GiB when the system does not say)."""
    try:
        return int(os.sysconf("SC_PHYS_PAGES")) * int(os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return 8 * 2**30


def estimate_memory(runs: Sequence[RunSpec], chunk_runs: int, timestep_s: float) -> tuple[int, str]:
    """The peak memory of one worker [bytes] and how it is made up, in words: the largest chunk (at
    most ``chunk_runs`` runs of one group) and, in it, the most logged runs open at once, each logging
    the spec's longest run."""
    groups: dict[tuple, list[int]] = {}
    for run in runs:
        counts = groups.setdefault(run.group, [0, 0])
        counts[0] += 1
        counts[1] += run.mcap
    chunk = min(chunk_runs, max((n for n, _ in groups.values()), default=0))
    logged = min(MAX_LOGGED_PER_CHUNK, chunk, max((m for _, m in groups.values()), default=0))
    steps = max((round(r.duration_s / timestep_s) for r in runs if r.mcap), default=0)
    total = BASE_BYTES + chunk * RUN_BYTES + logged * steps * LOG_BYTES_PER_STEP
    words = (f"{BASE_BYTES / 1e9:.1f} GB to start, {chunk} runs in a chunk at {RUN_BYTES / 1e3:.0f} kB each"
             + (f", {logged} open MCAP logs of {steps} steps at {LOG_BYTES_PER_STEP} bytes per step" if logged else ""))
    return total, words


def check_memory(runs: Sequence[RunSpec], chunk_runs: int, timestep_s: float) -> int:
    """:func:`estimate_memory`, or :class:`SpecError` with the estimate when it exceeds
    :func:`memory_budget_bytes`."""
    need, words = estimate_memory(runs, chunk_runs, timestep_s)
    have = memory_budget_bytes()
    if need > have:
        raise SpecError(f"the campaign needs about {need / 1e9:.1f} GB per worker ({words}); this machine has "
                        f"{have / 1e9:.1f} GB: lower campaign.chunk_runs, campaign.mcap or sweep.duration_s")
    return need


def most_workers(runs: Sequence[RunSpec], chunk_runs: int, timestep_s: float) -> int:
    """How many local worker processes this machine's memory (:func:`memory_budget_bytes`) holds at
    :func:`estimate_memory` each (at least 1)."""
    return max(1, memory_budget_bytes() // max(1, estimate_memory(runs, chunk_runs, timestep_s)[0]))


def check_workers(workers: int, runs: Sequence[RunSpec], chunk_runs: int, timestep_s: float) -> int:
    """``workers`` local worker processes, or :class:`~arm4dof.errors.UsageError` when this machine's memory
    (:func:`memory_budget_bytes`) cannot hold, at :func:`estimate_memory` each, the processes they start: at
    most one per run (each has a chunk of its own at most)."""
    started = min(workers, max(1, len(runs)))
    most = most_workers(runs, chunk_runs, timestep_s)
    if started > most:
        need, words = estimate_memory(runs, chunk_runs, timestep_s)
        raise UsageError(f"--workers {workers} is more than this machine holds: {started} processes of about "
                         f"{need / 1e9:.2g} GB each ({words}) and there are {memory_budget_bytes() / 1e9:.1f} GB, "
                         f"room for at most {most} workers")
    return workers
