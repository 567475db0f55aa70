"""One campaign per output directory: an advisory lock that names its holder and dies with it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import tomllib
from pathlib import Path

import pytest

from arm4dof.experiments.campaign.driver import run_campaign
from arm4dof.experiments.campaign.outdir import OutputDirBusy, OutputLock
from arm4dof.experiments.campaign.spec import parse_spec
from arm4dof.experiments.cli import main

from campaign_helpers import TINY, alive

ROOT = Path(__file__).resolve().parents[1]


def write(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def test_a_second_campaign_on_a_locked_directory_fails_at_once_naming_the_holder(tmp_path, capsys) -> None:
    specs = [write(tmp_path / "tiny.toml", TINY), write(tmp_path / "other.toml", TINY.replace("16", "8"))]
    out = tmp_path / "out"
    holder = subprocess.Popen([sys.executable, "-c", "import sys, time\n"
                               "from arm4dof.experiments.campaign.outdir import OutputLock\n"
                               f"with OutputLock({str(out)!r}):\n    print('locked', flush=True); time.sleep(60)"],
                              cwd=ROOT, stdout=subprocess.PIPE, text=True)
    try:
        assert holder.stdout.readline().strip() == "locked"
        for spec in specs:  # the same spec, and another one
            began = time.monotonic()
            assert main(["campaign", str(spec), "--out", str(out), "--workers", "0"]) == 2
            assert time.monotonic() - began < 5
            assert f"in use by another arm4dof process (PID {holder.pid}" in capsys.readouterr().err
        assert not (out / "runs").exists()
    finally:
        holder.kill()  # the kernel drops the lock of a killed holder
        holder.wait()
    assert run_campaign(parse_spec(tomllib.loads(TINY)), out_dir=out, workers=0, bar=False).new == 16
    with OutputLock(out), pytest.raises(OutputDirBusy, match=f"PID {os.getpid()}"):
        run_campaign(parse_spec(tomllib.loads(TINY)), out_dir=out, workers=0, resume=True, bar=False)


def test_a_forked_child_does_not_keep_the_lock(tmp_path) -> None:
    ready_r, ready_w = os.pipe()
    with OutputLock(tmp_path):
        pid = os.fork()
        if pid == 0:  # the child outlives the parent's hold
            os.write(ready_w, b"x")  # past fork's hooks
            time.sleep(3)
            os._exit(0)
        assert os.read(ready_r, 1) == b"x"
    try:
        with OutputLock(tmp_path):  # free again although the child still has the memory of it
            assert alive(pid)
    finally:
        os.kill(pid, signal.SIGKILL)
        os.waitpid(pid, 0)


def test_a_second_paper_run_on_a_locked_directory_fails_before_simulating(tmp_path, capsys) -> None:
    out = tmp_path / "paper"
    with OutputLock(out):
        began = time.monotonic()
        assert main(["paper", "--out", str(out), "--no-video", "--no-feedback-study"]) == 2
        assert time.monotonic() - began < 5
    assert f"in use by another arm4dof process (PID {os.getpid()}" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == [".lock"]  # nothing of the refused run


@pytest.mark.parametrize("inside", ["runs", "runs/x", "mcap"])
def test_a_campaign_inside_another_campaigns_runs_or_logs_is_refused(tmp_path, capsys, inside) -> None:
    """Its parts and report would land in the first campaign's dataset: pq.read_table(DIR/runs) reads
    subdirectories and fails on a PNG; --out beside them (a sibling of runs/) is fine."""
    spec = write(tmp_path / "tiny.toml", TINY)
    first = tmp_path / "first"
    assert main(["campaign", str(spec), "--out", str(first), "--workers", "0"]) == 0
    before = sorted(p.relative_to(first) for p in first.rglob("*"))
    capsys.readouterr()
    assert main(["campaign", str(spec), "--out", str(first / inside), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert f"the {inside.split('/')[0]}/ of the campaign in {first}" in err and err.count("\n") == 1, err
    assert sorted(p.relative_to(first) for p in first.rglob("*")) == before
    assert main(["campaign", str(spec), "--out", str(first / "beside"), "--workers", "0"]) == 0


@pytest.mark.parametrize("inside", ["runs", "runs/x", "mcap"])
def test_a_campaign_whose_runs_or_logs_hold_another_campaign_is_refused(tmp_path, capsys, inside) -> None:
    """The other way round: a campaign already in DIR/runs (or deeper, or in DIR/mcap) would be read with DIR's
    dataset by pq.read_table(DIR/runs); a campaign in DIR is refused before it writes anything there."""
    spec = write(tmp_path / "tiny.toml", TINY)
    first = tmp_path / "second" / inside
    assert main(["campaign", str(spec), "--out", str(first), "--workers", "0"]) == 0
    before = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*"))
    capsys.readouterr()
    assert main(["campaign", str(spec), "--out", str(tmp_path / "second"), "--workers", "0"]) == 2
    err = capsys.readouterr().err
    assert f"{first}" in err and "campaign" in err and err.count("\n") == 1, err
    assert sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*")) == before
