"""Kill ``arm4dof campaign`` at random moments and check that nothing outlives it or hangs.

Each trial starts a campaign of long runs (every run logged to MCAP), waits a random delay,
sends one signal and then watches:

* the exit: status, the wall time from the signal to the exit [s], whether stderr holds a traceback;
* the workers: every child the campaign had just before the signal must be gone within 2 s of
  the campaign's exit (``ps``-free: ``/proc/<pid>``, a zombie counts as gone).

The trials draw the start method of the workers (``fork``, what the CLI uses, or ``spawn``, which
the campaign falls back to when another Python thread runs; forced here by starting one), the
number of workers (0, 1, 2), the signal (SIGKILL, SIGTERM, SIGINT to the campaign only, SIGINT to
its process group as a Ctrl-C does) and the delay (0.2 .. 6 s: before, during and after the
workers start). Run from the repository root::

    python benchmarks/kill_stress.py [--trials 40] [--seed 0]

It prints one line per trial and a summary; the exit status is 1 if any trial left a worker,
took longer than ``--max-exit-s`` to exit after SIGTERM or SIGINT, exited with the wrong status,
or printed a traceback.
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tests"))
from campaign_helpers import alive, children  # noqa: E402 - the tests' /proc readers

SPEC = """[campaign]
name = "stress"
mcap = "all"
chunk_runs = 1

[sweep]
controller = ["velocity"]
duration_s = 600.0
seed = { count = 4 }
"""

#: A command line's ``python -c`` prefix that forces spawned workers (a second Python thread runs).
SPAWN = ("import sys, threading, time; threading.Thread(target=time.sleep, args=(1e6,), daemon=True).start(); "
         "from arm4dof.experiments.cli import main; sys.exit(main(sys.argv[1:]))")
SIGNALS = {"KILL": (signal.SIGKILL, False), "TERM": (signal.SIGTERM, False), "INT": (signal.SIGINT, False),
           "INT-group": (signal.SIGINT, True)}


def trial(rng: random.Random, spec: Path, work: Path, k: int) -> dict:
    """One start, signal and watch; returns what it saw."""
    method, workers = rng.choice(["fork", "spawn"]), rng.choice([0, 1, 2])
    name, delay = rng.choice(list(SIGNALS)), rng.uniform(0.2, 6.0)
    signum, group = SIGNALS[name]
    head = [sys.executable, "-m", "arm4dof.experiments"] if method == "fork" else [sys.executable, "-c", SPAWN]
    cmd = head + ["campaign", str(spec), "--out", str(work / f"t{k}"), "--workers", str(workers)]
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, start_new_session=True)
    time.sleep(delay)
    kids = children(proc.pid)
    sent = time.monotonic()
    (os.killpg if group else os.kill)(proc.pid, signum)
    try:
        _, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        os.killpg(proc.pid, signal.SIGKILL)
        _, err = proc.communicate()
    exit_s = time.monotonic() - sent
    deadline = time.monotonic() + 2.0
    while any(alive(p) for p in kids) and time.monotonic() < deadline:
        time.sleep(0.05)
    left = [p for p in kids if alive(p)]
    for p in left:
        os.kill(p, signal.SIGKILL)
    text = err.decode(errors="replace")
    startup = "Traceback" in text and "arm4dof/experiments/cli.py" not in text  # before main() ran
    return {"method": method, "workers": workers, "signal": name, "delay_s": delay, "children": len(kids),
            "status": proc.returncode, "exit_s": exit_s, "left": len(left), "startup": startup,
            "traceback": "Traceback" in text and not startup}


def verdict(r: dict, max_exit_s: float) -> str:
    """What is wrong with a trial ("" if nothing). A signal before the CLI set its handlers ends the
    process by the signal itself (status -N), which is also a correct end; a SIGINT while Python
    still imports the package prints Python's own traceback (counted apart, as ``startup``)."""
    signum = SIGNALS[r["signal"]][0]
    wrong = []
    if r["left"]:
        wrong.append(f"{r['left']} worker(s) alive 2 s after the exit")
    if r["status"] not in (-signum, 128 + signum):
        wrong.append(f"exit status {r['status']}")
    if signum != signal.SIGKILL and r["exit_s"] > max_exit_s:
        wrong.append(f"exited {r['exit_s']:.1f} s after the signal")
    if r["traceback"]:
        wrong.append("a traceback on stderr")
    return "; ".join(wrong)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--trials", type=int, default=40)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--max-exit-s", type=float, default=5.0, help="longest allowed exit after SIGTERM/SIGINT [s]")
    args = ap.parse_args()
    # A shell starts a background job with SIGINT ignored, and the children would inherit that: a
    # handler here gives them the default disposition instead, as a terminal's programs have.
    signal.signal(signal.SIGINT, signal.default_int_handler)
    rng, bad, startup = random.Random(args.seed), 0, 0
    exits: dict[str, list[float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "stress.toml"
        spec.write_text(SPEC)
        for k in range(args.trials):
            r = trial(rng, spec, Path(tmp), k)
            wrong = verdict(r, args.max_exit_s)
            bad += bool(wrong)
            startup += r["startup"]
            exits.setdefault(r["signal"], []).append(r["exit_s"])
            print(f"{k:3d} {r['method']:5s} workers={r['workers']} {r['signal']:9s} after {r['delay_s']:4.1f} s: "
                  f"{r['children']} children, status {r['status']}, exit {r['exit_s']:.2f} s, {r['left']} left"
                  f"{' (during start-up)' if r['startup'] else ''}{'  <-- ' + wrong if wrong else ''}", flush=True)
    for name, times in sorted(exits.items()):
        times.sort()
        print(f"{name:9s}: {len(times)} trials, exit after the signal median {times[len(times) // 2]:.2f} s, "
              f"max {times[-1]:.2f} s")
    print(f"{args.trials - bad} of {args.trials} trials clean; {startup} signal(s) landed during Python's start-up")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
