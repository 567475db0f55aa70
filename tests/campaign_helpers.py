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
