"""What the process-fault tests (campaigns, the paper pool) share: a tiny spec and process probes."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

#: 16 velocity runs of 20 ms: a campaign that takes a second or two.
TINY = """
[campaign]
name = "tiny"
[sweep]
controller = "velocity"
duration_s = 0.02
noise_rad = 0.01
seed = { count = 16 }
"""


def alive(pid: int) -> bool:
    """``pid`` exists and is not a zombie."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def children(pid: int) -> list[int]:
    """PIDs whose parent is ``pid``, from /proc."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def wait_gone(pids: list[int], timeout_s: float) -> list[int]:
    """Wait up to ``timeout_s`` for ``pids`` to end; return those still alive (and SIGKILL them,
    so that a failing test leaves nothing behind)."""
    deadline = time.monotonic() + timeout_s
    while any(alive(p) for p in pids) and time.monotonic() < deadline:
        time.sleep(0.02)
    left = [p for p in pids if alive(p)]
    for pid in left:
        os.kill(pid, signal.SIGKILL)
    return left


@contextlib.contextmanager
def group_reaped(proc: subprocess.Popen) -> Iterator[subprocess.Popen]:
    """Within the block, ``proc`` (the leader of its own process group) runs; on leaving, a group
    that is still running is SIGKILLed and reaped, so that a failing test leaves nothing behind."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait()
