"""How much memory this process may still take, for refusing a run or a batch before allocating it."""

from __future__ import annotations

from typing import Any

from arm4dof.controllers.errors import check_positive_int
from arm4dof.errors import UsageError

__all__ = ["available_memory_bytes", "check_count", "require_memory"]


def available_memory_bytes() -> int | None:
    """Memory this process may still take [bytes]: ``MemAvailable`` of ``/proc/meminfo``, capped
    by a cgroup v2 ``memory.max``; None where neither can be read."""
    found = []
    try:
        with open("/proc/meminfo") as fh:
            found += [int(line.split()[1]) * 1024 for line in fh if line.startswith("MemAvailable:")]
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open("/sys/fs/cgroup/memory.max") as fh, open("/sys/fs/cgroup/memory.current") as cur:
            found.append(int(fh.read()) - int(cur.read()))
    except (OSError, ValueError):  # no cgroup v2, or "max"
        pass
    return min(found) if found else None


def require_memory(need_bytes: int, what: str, advice: str) -> None:
    """Raise :class:`UsageError` when ``need_bytes`` exceeds :func:`available_memory_bytes` (nothing
    where that is unknown). ``what`` describes the estimate ("16 envs at 250 kB each"), ``advice`` the fix."""
    free = available_memory_bytes()
    if free is not None and need_bytes > free:
        raise UsageError(f"{what} need about {need_bytes / 2**30:.3g} GiB, but only {free / 2**30:.1f} GiB "
                         f"is available: {advice}")


def check_count(count: Any, what: str, bytes_each: int, unit: str) -> int:
    """``count`` as an int, or :class:`UsageError` for anything but an integer >= 1 and, before anything is
    allocated, for ``count`` times ``bytes_each`` past :func:`require_memory`; ``what`` names the argument,
    ``unit`` what it counts ("envs", "simulations")."""
    count = check_positive_int(what, count, error=UsageError)
    require_memory(count * bytes_each, f"{what} = {count} {unit} at {bytes_each / 1e3:.0f} kB each",
                   f"choose a smaller {what}")
    return count
