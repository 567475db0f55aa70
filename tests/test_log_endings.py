"""How a run log says its run ended: the end record the recorder writes, and what ``inspect`` makes of it.

The truth is the official ``mcap`` reader's view of the metadata records, and, for an interrupted
run, the real signal sent to a real ``arm4dof run`` process.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader

from arm4dof.assets import load_model
from arm4dof.envs.logs.provenance import END_RECORD
from arm4dof.envs.logs.recorder import Recorder
from arm4dof.experiments.cli import main
from arm4dof.experiments.reach import run_reach


def _end_record(path: Path) -> dict[str, str]:
    with open(path, "rb") as f:
        records = [m for m in make_reader(f, validate_crcs=True).iter_metadata() if m.name == END_RECORD]
    assert len(records) == 1
    return dict(records[0].metadata)


def test_a_run_that_ends_normally_says_closed_up_to_its_last_sample(tmp_path: Path, capsys) -> None:
    path = tmp_path / "ok.mcap"
    run_reach("velocity", duration_s=0.05, mcap_path=path)
    end = _end_record(path)
    assert end["outcome"] == "closed" and float(end["last_sample_s"]) == pytest.approx(0.05, abs=1e-12)
    assert main(["inspect", str(path)]) == 0
    assert "ended early" not in capsys.readouterr().out


def test_a_failed_run_says_so_and_inspect_names_the_error(tmp_path: Path, capsys) -> None:
    path = tmp_path / "failed.mcap"
    with pytest.raises(ValueError, match="boom"):
        with Recorder(path, load_model(), metadata={"duration_s": "1.0"}):
            raise ValueError("boom")
    end = _end_record(path)
    assert end == {"outcome": "failed", "reason": "ValueError: boom", "last_sample_s": ""}
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert "ended early (failed: ValueError: boom) before any sample" in out
    assert "messages: 0: the log holds no samples" in out
    assert "duration [s]" not in out and "a recovered log with a gap" not in out  # the confusing note


def test_an_interrupted_run_log_says_how_much_of_the_run_it_covers(tmp_path: Path, capsys) -> None:
    """A real ``arm4dof run`` of 30 s stopped by SIGINT once its log has grown: the log is whole, and
    inspect says that its metrics cover the part before the signal, not the run's 30 s."""
    path = tmp_path / "cut.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "arm4dof.experiments", "run", "--controller", "velocity",
                             "--duration-s", "30", "--mcap", str(path)],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while proc.poll() is None and (not path.exists() or path.stat().st_size < 200_000) and time.monotonic() < deadline:
        time.sleep(0.05)
    os.kill(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130 and "Traceback" not in err, err
    end = _end_record(path)
    assert end["outcome"] == "interrupted" and end["reason"] == "interrupted by SIGINT"
    last = float(end["last_sample_s"])
    assert 0 < last < 30
    assert main(["inspect", str(path)]) == 0
    out = capsys.readouterr().out
    assert (f"ended early (interrupted by SIGINT) after t = {last:.3f} s; the metrics below cover only that part "
            "of the run's duration_s = 30.0 s") in out


def test_every_campaign_log_holds_the_state_at_t_equal_T(tmp_path: Path) -> None:
    from arm4dof.experiments.campaign.batch_runner import run_chunk
    from arm4dof.experiments.campaign.runspec import RunSpec

    runs = [RunSpec(run_id=f"r{i}", controller="velocity", duration_s=d, mcap=True) for i, d in enumerate((0.05, 0.12))]
    rows = run_chunk(runs, nthread=1, mcap_dir=str(tmp_path))
    for run, row in zip(runs, rows):
        with open(row["mcap_file"], "rb") as f:
            times = [m.log_time for _, _, m in make_reader(f).iter_messages(topics=["/joint_states"])]
        assert max(times) == round(run.duration_s * 1e9)  # each run its own T, in one batch
        assert float(_end_record(Path(row["mcap_file"]))["last_sample_s"]) == pytest.approx(run.duration_s)
