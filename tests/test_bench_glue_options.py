"""benchmarks/bench_glue.py refuses options whose steps run past its rollouts' reference table.

Past the table's last row the task computes each reference afresh, several times slower, so the timings
would no longer be those of a campaign's step; the check runs before any rollout is built.
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def bench_glue(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import bench_glue

    def no_run(*args, **kwargs):
        raise AssertionError("measure() ran")

    monkeypatch.setattr(bench_glue, "measure", no_run)
    return bench_glue


def test_steps_past_the_reference_table_are_refused(bench_glue, monkeypatch, capsys):
    steps = (bench_glue.RUN_STEPS - bench_glue.WARMUP_STEPS) // (2 * 15) + 1  # loop and in-loop turns, 15 repeats
    monkeypatch.setattr(sys, "argv", ["bench_glue.py", "--repeats", "15", "--steps", str(steps)])
    with pytest.raises(SystemExit) as exc:
        bench_glue.main()
    assert exc.value.code == 2 and "--steps" in capsys.readouterr().err


def test_steps_within_the_table_reach_the_measurement(bench_glue, monkeypatch):
    steps = (bench_glue.RUN_STEPS - bench_glue.WARMUP_STEPS) // (2 * 15)
    monkeypatch.setattr(sys, "argv", ["bench_glue.py", "--repeats", "15", "--steps", str(steps)])
    with pytest.raises(AssertionError, match="measure"):
        bench_glue.main()
