"""Progress of a campaign on stderr: a tqdm bar with runs/s and the ETA, and a final line.

The bar is drawn only when stderr is a terminal; the final line is always printed.
"""

from __future__ import annotations

import sys
import time
from typing import TextIO

from arm4dof.experiments.progress_bar import Bar

__all__ = ["Progress"]


class Progress:
    """Counts finished runs.

    Args:
        name: Campaign name, shown before the bar.
        total: Runs in the campaign.
        done: Runs already done before this call (resumed).
        stream: Where to draw; default ``sys.stderr``.
        bar: Draw the bar; default only when ``stream`` is a terminal.
    """

    def __init__(self, name: str, *, total: int, done: int = 0, stream: TextIO | None = None,
                 bar: bool | None = None) -> None:
        self.name, self.total, self.resumed = name, total, done
        self.stream = stream or sys.stderr
        self.new, self.closed = 0, False
        self._start = time.perf_counter()
        show = self.stream.isatty() if bar is None else bar
        self._bar = Bar(total=total, initial=done, unit="run", desc=name, file=self.stream,
                         disable=not show, dynamic_ncols=True, smoothing=0.1, miniters=1)

    def advance(self, runs: int) -> None:
        """Count ``runs`` more finished runs."""
        self.new += runs
        self._bar.update(runs)

    @property
    def elapsed_s(self) -> float:
        """Wall time since the start [s]."""
        return time.perf_counter() - self._start

    def close(self, out: str, *, show: bool = True) -> str:
        """Close the bar and return the final line, printing it if ``show``; ``closed`` is then True."""
        self.closed = True
        self._bar.close()
        rate = self.new / self.elapsed_s if self.elapsed_s > 0 else 0.0
        resumed = f", {self.resumed} resumed" if self.resumed else ""
        line = (f"campaign {self.name}: {self.resumed + self.new}/{self.total} runs done "
                f"({self.new} new in {self.elapsed_s:.1f} s, {rate:.1f} runs/s{resumed}) -> {out}")
        if show:
            print(line, file=self.stream, flush=True)
        return line
