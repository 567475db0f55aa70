"""``arm4dof paper``'s worker processes: the same outputs as one process, and no worker left behind.

Checked against the serial path (the same job functions called in this process), with real
processes and signals, /proc and the official MCAP reader.
"""

from __future__ import annotations

import os
import pickle
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader

from arm4dof.envs.logs.recorder_safety import RecordingInterrupted
from arm4dof.envs.render import grid
from arm4dof.errors import Interrupted, UsageError
from arm4dof.experiments import feedback_study
from arm4dof.experiments.paper import paper_run
from arm4dof.experiments.paper_pool import PaperPool
from arm4dof.experiments.reach import run_reach

from campaign_helpers import children, group_reaped, wait_gone

ROOT = Path(__file__).resolve().parents[1]


def test_a_run_in_a_worker_is_the_run_in_this_process(tmp_path: Path) -> None:
    kwargs = {"weights": "model", "horizon_s": 0.05, "image_hz": 0.0, "start": "consistent"}
    here = paper_run("energy", mcap_dir=None, **kwargs)
    with PaperPool(2) as pool:
        there = pool.submit(paper_run, "energy", mcap_dir=tmp_path, **kwargs).result()
        rows = feedback_study.run_study(("velocity",), (2e-3, 1e-3), ("off",), pool=pool)
    assert np.array_equal(here.run.trace.q_rad, there.run.trace.q_rad)
    assert here.eq64_excess == there.eq64_excess and here.sgn == there.sgn
    assert [r["timestep_s"] for r in rows] == [2e-3, 1e-3]  # the order of the rows, not of completion
    assert rows[1]["max_tip_error_m"] == run_reach("velocity", timestep_s=1e-3, feedback="off").summary[
        "max_tip_error_m"]
    with open(tmp_path / "energy.mcap", "rb") as fh:
        assert make_reader(fh).get_summary() is not None  # closed by its worker


def test_video_frames_drawn_in_workers_are_the_frames_drawn_here() -> None:
    runs = [run_reach(n, horizon_s=0.1).trace for n in ("velocity", "energy")]
    plan = grid.grid_plan(runs, columns=2, fps=20, tile_width=64, tile_height=48, speed=0.5, clock=True,
                           shadows=False, multisample=False)
    here = grid.grid_frames(plan, 0, plan.n_frames)
    with PaperPool(2) as pool:
        chunks = [pool.submit(grid.grid_frames, plan, k, k + 3) for k in range(0, plan.n_frames, 3)]
        there = [f for c in chunks for f in c.result()]
    assert len(there) == len(here) == plan.n_frames
    assert all(np.array_equal(a, b) for a, b in zip(here, there))
    assert not np.array_equal(here[0], here[-1])  # the arm moved: frames follow the run's states


def test_interrupts_cross_the_pool_as_themselves() -> None:
    for exc in (RecordingInterrupted(signal.SIGINT), Interrupted(signal.SIGTERM)):
        back = pickle.loads(pickle.dumps(exc))
        assert type(back) is type(exc) and back.signum == exc.signum and str(back) == str(exc)


@pytest.mark.parametrize("workers", [0, 65, 1.5, True])
def test_a_bad_worker_count_is_refused(workers) -> None:
    """True passed the pool's own isinstance(int) test as 1 worker; the count is checked as every count is."""
    with pytest.raises(UsageError, match=r"^workers must be an integer in 1\.\.64, got "):
        PaperPool(workers)


def _sigint_default() -> None:
    """In the child before exec: SIGINT's default action, whatever this suite inherited (``nohup ... &``
    starts it with SIGINT ignored, and the run keeps an inherited SIG_IGN by design)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _paper(tmp_path: Path) -> subprocess.Popen:
    """``arm4dof paper`` without the video, in a process group of its own, with SIGINT's default action."""
    return subprocess.Popen([sys.executable, "-m", "experiments", "paper", "--out", str(tmp_path), "--no-video",
                             "--workers", "2"], cwd=ROOT, start_new_session=True, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, preexec_fn=_sigint_default)


def _workers(proc: subprocess.Popen, tmp_path: Path, timeout_s: float = 60) -> list[int]:
    """Wait until the run's first log has data; return its worker PIDs."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and proc.poll() is None:
        if any(p.stat().st_size > 20_000 for p in tmp_path.glob("*.mcap")) and len(children(proc.pid)) >= 2:
            return children(proc.pid)
        time.sleep(0.02)
    raise AssertionError(f"no worker started: {proc.stderr.read() if proc.poll() is not None else ''}")


def _stopped(tmp_path: Path, act) -> tuple[subprocess.Popen, str, list[int], set[str], float]:
    """Start the paper run, call ``act(proc, workers)`` once its first log has data, wait for the end;
    return the process, its stderr, the workers, the logs there were at ``act`` and the seconds it took."""
    with group_reaped(_paper(tmp_path)) as proc:
        workers = _workers(proc, tmp_path)
        logs_then, sent = {p.name for p in tmp_path.glob("*.mcap")}, time.monotonic()
        act(proc, workers)
        _, err = proc.communicate(timeout=60)
        took_s = time.monotonic() - sent
    assert wait_gone(workers, 3.0) == [], "workers outlived the paper run"
    return proc, err, workers, logs_then, took_s


def _every_log_has_its_summary(tmp_path: Path) -> None:
    for log in tmp_path.glob("*.mcap"):  # each log that a worker was writing was closed by its recorder
        with open(log, "rb") as fh:
            assert make_reader(fh).get_summary() is not None, log.name


@pytest.mark.parametrize("how", ["SIGKILL", "SIGINT to the group"])
def test_a_stopped_paper_run_leaves_no_worker(tmp_path: Path, how: str) -> None:
    def act(proc, workers):
        if how == "SIGKILL":
            proc.kill()  # the parent only, as kill -9 PID does
        else:
            os.killpg(proc.pid, signal.SIGINT)  # Ctrl-C at a terminal

    proc, err, *_ = _stopped(tmp_path, act)
    if how != "SIGKILL":
        assert proc.returncode == 128 + signal.SIGINT, err
        assert "Traceback" not in err and "interrupted by SIGINT" in err, err
        _every_log_has_its_summary(tmp_path)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_to_the_parent_alone_stops_the_run(tmp_path: Path, signum: int) -> None:
    """``kill PID`` (or a service manager's SIGTERM) reaches the parent only: the workers must be stopped
    by it, no queued run may start after the signal, and each log already begun keeps its summary."""
    proc, err, _, logs_then, took_s = _stopped(tmp_path, lambda proc, workers: os.kill(proc.pid, signum))
    assert proc.returncode == 128 + signum, err
    assert "Traceback" not in err and f"interrupted by {signal.Signals(signum).name}" in err, err
    # The run takes 10 s or more after its first log has data; stopping is a matter of one log's close.
    assert took_s < 8.0, f"the parent exited {took_s:.1f} s after the signal"
    assert {p.name for p in tmp_path.glob("*.mcap")} <= logs_then, "a queued run started after the signal"
    _every_log_has_its_summary(tmp_path)


def test_a_killed_worker_ends_the_run_with_a_clear_error(tmp_path: Path) -> None:
    proc, err, *_ = _stopped(tmp_path, lambda proc, workers: os.kill(workers[0], signal.SIGKILL))  # OOM killer
    assert proc.returncode == 1 and "Traceback" not in err and "No frames have been written" not in err, err
    message = next(line for line in err.splitlines() if "error: a worker process ended" in line)
    running = re.findall(r"paper_run\('(\w+)'\)", message)  # the jobs running then, not the first one queued
    assert running and all((tmp_path / f"{name}.mcap").exists() for name in running), (message, os.listdir(tmp_path))
    assert "arm4dof recover" in message and "whole" not in message, message


def test_the_default_takes_every_usable_cpu_whatever_the_load(monkeypatch) -> None:
    from arm4dof.experiments import paper_pool
    from arm4dof.experiments.campaign import backends

    monkeypatch.setattr(paper_pool.os, "getloadavg", lambda: (9.0, 9.0, 9.0), raising=False)
    for cpus, expected in (([0], 1), ([0, 1], 2), (list(range(100)), 64)):
        monkeypatch.setattr(backends, "usable_cpus", lambda cpus=cpus: cpus)
        assert paper_pool.default_workers() == expected


_FORK_SCRIPT = """
import sys
from arm4dof.envs.render import gl_backend, offscreen
from arm4dof.experiments import paper_pool
from arm4dof.experiments.cli import main

made = []
class Pool(paper_pool.PaperPool):
    def __init__(self, *a, **k):
        super().__init__(*a, **k)
        made.append(self.start_method)
paper_pool.PaperPool = Pool
import arm4dof.experiments.cmd_paper as cmd
cmd.PaperPool = Pool
print("=", Pool(1).start_method, Pool(1, fork=True).start_method)
made.clear()
rc = main(["paper", "--out", sys.argv[1], "--horizon-s", "0.05", "--no-feedback-study", "--workers", "2"])
print("=", rc, made, gl_backend.gl_context_made())
from arm4dof.assets import load_model
offscreen.OffscreenRenderer(load_model(), width=16, height=16)
print("=", Pool(1, fork=True).start_method)
"""


def test_only_the_paper_command_forks_its_workers_and_never_after_a_gl_context(tmp_path: Path) -> None:
    """``arm4dof paper`` asks for a fork (its parent renders nothing; the workers render the video and the
    logs' images); any other pool spawns unless asked, since another library's GL context (``mujoco.Renderer``)
    is invisible to arm4dof; a fork asked for is refused once arm4dof has made a context."""
    out = subprocess.run([sys.executable, "-c", _FORK_SCRIPT, str(tmp_path)], cwd=tmp_path, capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    asked, paper, refused = [line[2:] for line in out.stdout.splitlines() if line.startswith("= ")]
    assert asked == "spawn fork", out.stdout
    assert paper == "0 ['fork'] False", out.stdout
    assert refused == "spawn", out.stdout
    assert (tmp_path / "paper.mp4").stat().st_size > 0


def test_a_numpy_integer_worker_count_is_taken_as_an_int() -> None:
    """check_int_in accepts numpy integers (is_int): the pool keeps the int it returns, where np.int64(2) went on
    to RawArray and failed with a TypeError, neither taken nor refused with a UsageError."""
    import numpy as np

    from arm4dof.experiments.paper_pool import PaperPool

    pool = PaperPool(np.int64(1))
    try:
        assert pool.workers == 1 and type(pool.workers) is int
    finally:
        pool.close()
