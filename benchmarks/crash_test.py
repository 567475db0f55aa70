"""Crash test of the MCAP recorder: SIGKILL a recording run mid-way, recover the file, count.

The child records the paper's reach with :class:`arm4dof.envs.logs.recorder.Recorder` in a plain loop and
publishes, after every step, into a shared memory-mapped file: messages written, messages
flushed, the wall time of the last flush, the simulated time and the most messages one step wrote. The
shared page survives the SIGKILL, so the parent knows what had been written when the child died: the
counts of its last published step, and at most one step more (a kill between a step's writes and its
publication, whose messages the background flush may already have handed to the OS).

Run from the repository root::

    python benchmarks/crash_test.py [--kill-after-s 2.0] [--json]

Prints messages written, messages recovered, and the seconds lost (simulated time, and wall
time since the last flush).
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


FIELDS = ("written", "flushed", "last_flush_wall_ns", "sim_time_ns", "started", "step_max")


def child(mcap: Path, shm: Path, duration_s: float) -> None:
    """Record a long reach, publishing the recorder's counters after every step."""
    from arm4dof import controllers
    from arm4dof.assets import load_model
    from arm4dof.envs.core import DataStepper, ReachTask, Rollout
    from arm4dof.envs.logs.provenance import mcap_metadata, provenance
    from arm4dof.envs.logs.recorder import Recorder
    from arm4dof.envs.logs.sink import McapSink

    stats = np.memmap(shm, dtype=np.int64, mode="r+", shape=(len(FIELDS),))
    model = load_model()
    ctrl = controllers.make("velocity", controllers.Robot(model))
    with Recorder(mcap, model, metadata=mcap_metadata(provenance(model, controller="velocity", options=ctrl.options(), start_rule=None, seed=None)), controller="velocity") as rec:
        def publish(record) -> None:
            stats[5] = max(int(stats[5]), rec.message_count - int(stats[0]))  # before the count it is taken from
            stats[:4] = (rec.message_count, rec.flushed_message_count, int(rec.last_flush_wall_s * 1e9),
                         int(round(float(record.state.time_s[0]) * 1e9)))
            stats[4] = 1

        task = ReachTask(timestep_s=model.opt.timestep, duration_s=duration_s)
        Rollout(DataStepper(model, ctrl.robot), task, ctrl, sinks=[McapSink(rec), publish]).run()


def crash_once(workdir: Path, *, kill_after_s: float = 2.0, duration_s: float = 60.0) -> dict:
    """Start the child, SIGKILL it ``kill_after_s`` after its first step, recover, and count."""
    from arm4dof.assets import load_model
    from arm4dof.envs.logs.mcap_io import decoded_messages, recover

    mcap, shm = workdir / "crash.mcap", workdir / "crash.stats"
    np.memmap(shm, dtype=np.int64, mode="w+", shape=(len(FIELDS),)).flush()
    proc = subprocess.Popen([sys.executable, __file__, "--child", str(mcap), str(shm), str(duration_s)],
                            cwd=ROOT)
    stats = np.memmap(shm, dtype=np.int64, mode="r", shape=(len(FIELDS),))
    deadline = time.monotonic() + 60
    while not stats[4] and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.01)
    if not stats[4]:
        proc.kill()
        raise RuntimeError(f"the recording child did not start (exit code {proc.poll()})")
    time.sleep(kill_after_s)
    os.kill(proc.pid, signal.SIGKILL)
    killed_wall_ns = time.time_ns()
    proc.wait()
    written, flushed, last_flush_ns, sim_ns = (int(v) for v in stats[:4])
    step_max = int(stats[5])
    res = recover(mcap)
    decoded = sum(1 for _ in decoded_messages(res.out))
    last_s = res.last_time_s or 0.0
    return {"exit_signal": -proc.returncode, "messages_written": written, "messages_flushed": flushed,
            "messages_per_step_max": step_max,
            "messages_recovered": res.messages, "messages_decoded": decoded,
            "messages_lost": written - res.messages, "sim_time_written_s": sim_ns * 1e-9,
            "sim_time_recovered_s": last_s, "sim_seconds_lost": sim_ns * 1e-9 - last_s,
            "timestep_s": load_model().opt.timestep,  # the recovered time may lead the published one by a step
            "wall_seconds_since_last_flush": (killed_wall_ns - last_flush_ns) * 1e-9,
            "torn_file_bytes": mcap.stat().st_size, "stopped_by": res.stopped_by}


def main() -> int:
    """Command line: run one crash test and print its numbers."""
    if len(sys.argv) == 5 and sys.argv[1] == "--child":
        child(Path(sys.argv[2]), Path(sys.argv[3]), float(sys.argv[4]))
        return 0
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kill-after-s", type=float, default=2.0, help="wall time after the first step")
    ap.add_argument("--json", action="store_true", help="print one JSON line only")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        out = crash_once(Path(tmp), kill_after_s=args.kill_after_s)
    if args.json:
        print(json.dumps(out))
    else:
        for key, value in out.items():
            print(f"{key:<32} {value:.3f}" if isinstance(value, float) else f"{key:<32} {value}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
