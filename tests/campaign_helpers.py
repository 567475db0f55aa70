"""What the campaign fault tests share: a tiny spec and a process probe."""

from __future__ import annotations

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
