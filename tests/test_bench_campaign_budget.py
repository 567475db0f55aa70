"""benchmarks/bench_campaign.py: where the like-for-like goal's allowance goes, from one case's seconds.

At the goal g a campaign may take ``stopped / g``, i.e. ``stopped (1 / g - 1)`` beyond raw stepping;
``print_budget`` must split what it took into the part outside its chunks (wall minus the chunks' wall per
worker) and the part inside them beyond raw stepping, and name the share of the allowance the first takes.
"""

from __future__ import annotations

from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parent.parent / "benchmarks"


@pytest.fixture
def bench(monkeypatch):
    monkeypatch.syspath_prepend(str(BENCHMARKS))
    import bench_campaign

    return bench_campaign


def test_budget_splits_the_time_beyond_raw(bench, capsys):
    stopped = 1.7  # at 85 %: 2.0 s in all, 0.3 s beyond raw
    out = {("velocity", "paper"): {"stopped": [stopped, stopped, stopped], "campaign": [2.3, 2.4, 2.5],
                                   "chunks": [2.2, 2.25, 2.3]},
           ("energy", None): {"stopped": [stopped], "campaign": [2.0], "chunks": [1.94]}}
    bench.print_budget(out)
    lines = capsys.readouterr().out.splitlines()
    velocity = lines[2].split()
    assert velocity[:2] == ["velocity", "paper"]
    assert [float(v) for v in velocity[2:5]] == pytest.approx([0.3, 0.15, 0.55], abs=1e-3)
    assert velocity[5] == "50%"
    energy = lines[3].split()
    assert [float(v) for v in energy[2:5]] == pytest.approx([0.3, 0.06, 0.24], abs=1e-3)
    assert energy[5] == "20%"
    assert "spends 20% or more of that allowance (least: energy)" in lines[4]


def test_chunk_seconds_are_shared_among_the_workers_that_ran(bench, monkeypatch):
    """A campaign starts no more processes than it has chunks: 2 chunks of 1.0 s under --workers 4 are 1.0 s per
    worker that ran, not 0.5 s (which put half a chunk 'outside the chunks')."""
    from types import SimpleNamespace

    rows = [{"chunk_id": "a", "chunk_wall_time_s": 1.0}, {"chunk_id": "a", "chunk_wall_time_s": 1.0},
            {"chunk_id": "b", "chunk_wall_time_s": 1.0}]
    table = SimpleNamespace(select=lambda cols: SimpleNamespace(to_pylist=lambda: rows))
    monkeypatch.setattr(bench, "RunDataset", lambda path: SimpleNamespace(read=lambda: table))
    monkeypatch.setattr(bench, "run_campaign", lambda spec, **kw: SimpleNamespace(
        new=3, run_wall_s=1.2, report_wall_s=0.1, run_cpu_s=2.0))
    assert bench.time_campaign("velocity", None, 3, 10, 4)[3] == pytest.approx(1.0)
    assert bench.time_campaign("velocity", None, 3, 10, 0)[3] == pytest.approx(2.0)  # in this process: one
