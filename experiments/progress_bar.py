"""The progress bar of the long commands (``paper``, ``optimal``, ``arm7``, ``campaign``): tqdm without its
monitor thread.

tqdm starts that thread with its first bar, disabled or not, and leaves it running after the bar closes. The
commands update their bars themselves, so they do not need it, and a process whose only Python thread is the main
one may fork a campaign's workers (:func:`~arm4dof.experiments.campaign.backends.pool_context`), where one more
thread means spawning them.
"""

from __future__ import annotations

from tqdm import tqdm

__all__ = ["Bar"]


class Bar(tqdm):
    """``tqdm`` with ``monitor_interval = 0``: no monitor thread."""

    monitor_interval = 0
