"""Crash safety: SIGKILL loses only the unflushed tail; SIGTERM/SIGINT leave a complete file."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from collections import Counter
from pathlib import Path

import pytest

from arm4dof.assets import load_model
from arm4dof.interrupts import interrupt_cause
from arm4dof.envs.logs.mcap_io import check_mcap, decoded_messages, recover
from arm4dof.errors import OutputFileError
from arm4dof.envs.logs.recorder import Recorder
from arm4dof.envs.logs.recorder_safety import RecordingInterrupted

ROOT = Path(__file__).resolve().parent.parent


def test_sigkill_then_recover():
    out = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "crash_test.py"), "--json",
                          "--kill-after-s", "1.5"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    r = json.loads(out.stdout.strip().splitlines()[-1])
    assert r["exit_signal"] == signal.SIGKILL
    assert 0 < r["messages_flushed"] <= r["messages_recovered"]
    # the last published count, plus at most the step the kill interrupted before it published
    assert r["messages_recovered"] <= r["messages_written"] + r["messages_per_step_max"]
    assert 0 < r["messages_per_step_max"] < 100
    assert r["messages_decoded"] == r["messages_recovered"]
    assert r["wall_seconds_since_last_flush"] < 1.0  # flushed at least once per wall second
    # a kill between a step's writes and its publication recovers that step: one h ahead of the published time
    assert -r["timestep_s"] * (1 + 1e-9) <= r["sim_seconds_lost"] < 2.0


def _run_cli(tmp_path: Path, duration_s: float) -> tuple[subprocess.Popen, Path]:
    path = tmp_path / "run.mcap"
    proc = subprocess.Popen([sys.executable, "-m", "experiments", "run", "--controller", "velocity",
                             "--duration-s", str(duration_s), "--mcap", str(path), "--image-hz", "0"],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while (not path.exists() or path.stat().st_size < 20_000) and time.monotonic() < deadline:
        time.sleep(0.05)  # wait for the first flushed chunk: the loop is running
    return proc, path


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_closes_the_file(tmp_path, sig):
    proc, path = _run_cli(tmp_path, 30.0)
    time.sleep(0.3)
    os.kill(proc.pid, sig)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 128 + sig, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1
    check_mcap(path)  # footer present
    counts = Counter(c.topic for c, _, _ in decoded_messages(path))
    per_step = {counts[t] for t in ("/joint_states", "/motors", "/tip", "/tip/reference", "/tf", "/controller")}
    assert len(per_step) == 1 and per_step.pop() > 0  # no step half-written
    res = recover(path)  # a complete file recovers whole
    assert res.messages == sum(counts.values())


def test_a_signal_during_a_write_waits_for_its_end(tmp_path):
    """A signal while the recorder writes a sample is deferred, and raised once the file is safe;
    anywhere else it is raised at once."""
    rec = Recorder(tmp_path / "run.mcap", load_model())
    rec._busy = True  # inside write_sample
    rec._on_signal(signal.SIGINT, None)  # deferred: no exception here
    rec._busy = False
    with pytest.raises(RecordingInterrupted):
        rec.close()  # the summary and footer are written first
    check_mcap(tmp_path / "run.mcap")
    other = Recorder(tmp_path / "other.mcap", load_model())
    try:
        with pytest.raises(RecordingInterrupted):  # anywhere else: at once
            other._on_signal(signal.SIGTERM, None)
    finally:
        other.close()


def test_a_signal_before_the_constructor_ends_leaves_no_handler_behind(tmp_path, monkeypatch):
    """A SIGTERM that the recorder's own handler takes while its constructor is still running (a
    paper worker asked to stop as it opens its next log) ends that constructor: the handlers go
    back to what they were, and the log is closed with the interrupt as its end."""
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}

    def signal_now(thread):
        signal.getsignal(signal.SIGTERM)(signal.SIGTERM, None)  # as if it came now: our handler raises

    monkeypatch.setattr("arm4dof.envs.logs.recorder.threading.Thread.start", signal_now)
    with pytest.raises(RecordingInterrupted):
        Recorder(tmp_path / "run.mcap", load_model())
    assert {s: signal.getsignal(s) for s in before} == before
    check_mcap(tmp_path / "run.mcap")
    ends = _metadata(tmp_path / "run.mcap", "arm4dof.end")
    assert [e["outcome"] for e in ends] == ["interrupted"] and "SIGTERM" in ends[0]["reason"], ends


def test_a_second_signal_waits_while_the_first_interrupt_unwinds(tmp_path):
    """A stopping pool repeats its SIGTERM: a second signal while the first interrupt unwinds
    towards close() must not cut that short, or the handlers would stay installed and the log open."""
    before = {s: signal.getsignal(s) for s in (signal.SIGTERM, signal.SIGINT)}
    rec = Recorder(tmp_path / "run.mcap", load_model())
    with pytest.raises(RecordingInterrupted):
        rec._on_signal(signal.SIGINT, None)  # the first: raised at once
    rec._on_signal(signal.SIGTERM, None)  # the repeat: deferred, nothing raised here
    rec.close(RecordingInterrupted(signal.SIGINT))  # the interrupt is already on its way: not raised again
    assert {s: signal.getsignal(s) for s in before} == before
    check_mcap(tmp_path / "run.mcap")


def _metadata(path: Path, name: str) -> list[dict[str, str]]:
    from mcap.reader import make_reader
    with open(path, "rb") as f:
        return [dict(m.metadata) for m in make_reader(f).iter_metadata() if m.name == name]


def test_interrupt_cause_finds_the_wrapped_keyboard_interrupt(wrapped_interrupt):
    assert isinstance(interrupt_cause(wrapped_interrupt), KeyboardInterrupt)
    assert interrupt_cause(SystemError("other")) is None


@pytest.mark.parametrize("own_thread", [True, False])
def test_a_background_flush_that_fails_is_raised_by_the_next_write_not_printed(tmp_path, monkeypatch, own_thread):
    """A full disk met by a flush thread (the recorder's own or a Flusher's) prints no thread traceback: the
    recorder's next write_sample raises an OutputFileError naming the log, from that OSError, so the run fails
    where its owner sees it."""
    import threading

    import mujoco
    import numpy as np

    from arm4dof.envs.logs import foxglove as fx
    from arm4dof.envs.logs.recorder_safety import Flusher

    printed = []
    monkeypatch.setattr(threading, "excepthook", printed.append)
    model = load_model()
    rec = Recorder(tmp_path / "run.mcap", model, handle_signals=False, flush_interval_s=0.002,
                   flush_in_background=own_thread)
    full = OSError(28, "No space left on device")

    def no_space() -> None:
        raise full

    monkeypatch.setattr(rec._writer, "flush", no_space)
    rec._dirty = True  # a sample is waiting to be flushed
    with Flusher([] if own_thread else [rec], interval_s=0.002):
        time.sleep(0.1)
    data = mujoco.MjData(model)
    mujoco.mj_kinematics(model, data)
    zeros = np.zeros(4)
    sample = fx.StepSample(time_s=0.0, tip_m=np.zeros(3), ref_m=np.zeros(3), tip_quat=None, criterion=None,
                           damping=0.0, saturated=None, q_rad=zeros, qd_rad_s=zeros, torque_nm=zeros,
                           voltage_v=zeros, current_a=zeros)
    with pytest.raises(OutputFileError) as raised:
        rec.write_sample(data, sample)
    assert raised.value.__cause__ is full and "run.mcap" in str(raised.value) and not printed
    rec._stop.set()
    rec._stream.close()
