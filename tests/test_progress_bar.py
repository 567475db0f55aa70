"""Long commands draw their progress without leaving a thread behind.

tqdm starts a monitor thread with its first bar, even a disabled one, and the thread outlives the bar. A process
with a thread besides the main one spawns a campaign's workers instead of forking them
(``campaign.backends.pool_context``), so a notebook that ran ``arm4dof paper`` would start every later campaign's
workers the slow way; and a test that a campaign leaves no thread failed after one.
"""

from __future__ import annotations

import threading

from arm4dof.experiments.cli import main
from arm4dof.experiments.progress_bar import Bar


def test_a_bar_starts_no_thread() -> None:
    before = set(threading.enumerate())
    with Bar(total=3, disable=None) as bar:
        bar.update(3)
    assert set(threading.enumerate()) == before


def test_the_paper_command_leaves_no_thread_behind(tmp_path) -> None:
    before = set(threading.enumerate())
    assert main(["paper", "--out", str(tmp_path), "--horizon-s", "0.01", "--no-video", "--image-hz", "0",
                 "--workers", "1"]) == 0
    assert {t.name for t in set(threading.enumerate()) - before} == set()
