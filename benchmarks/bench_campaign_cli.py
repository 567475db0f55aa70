"""``bench_campaign.py --cli``: the command line end to end against raw processes, in wall and CPU seconds.

``python -m arm4dof.experiments campaign SPEC --out DIR`` on N runs of the paper's example, in turns with raw
processes (``python -c``: import mujoco and arm4dof's model, then make and step batches at constant voltages):
``raw`` steps the campaign's chunks one after another and ``same`` the campaign's own batches (one thread per
worker side by side), both with MuJoCo as it ships; ``stopped`` steps the same batches with MuJoCo's timers
stopped, as the campaign's rollouts step (:mod:`arm4dof.envs.core.timers`): the like-for-like reference.
Every process pays its start, its bytecode cached by untimed warm-up runs (:mod:`child_env`); CPU seconds are
those of each process tree (``RUSAGE_CHILDREN``: the CLI's workers are waited for before it exits).

The command line runs under ``bench_cli_costs.py``'s harness, which notes when the first chunk was submitted and
when the last part was written, so that its time splits into start, stepping and end; a third raw process,
which imports and loads the model and steps nothing, gives the raw processes' own start. From these medians
each case prints what the 75 % goal (issue 15, goal 2) asks of the stepping: a CLI of ratio G takes raw / G, so
with its start and end as measured its stepping may take at most raw / G - start - end, which is a fraction
``need`` of the raw processes' stepping speed; ``ceiling`` is the ratio the CLI would reach with its stepping
as fast as raw's. Both are against ``stopped``, whose stepping is the same work as the CLI's; the verdicts
judge the CLI against ``raw`` (the reference the goal was set against) and against ``stopped``.
"""

from __future__ import annotations

import argparse
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from arm4dof.envs.core.timers import CLOCK_LIBRARY
from arm4dof.experiments.campaign.batch_runner import BATCH_RUNS
from arm4dof.experiments.campaign.spec import DEFAULT_CHUNK_RUNS
from bench_campaign import campaign_batches, cases, cpu_s
from bench_cli_costs import harness_command, phases, spec_text
from child_env import bytecode_note, child_env

#: The command line's fraction of raw processes, end to end on 2048 runs (issue 15, goal 2).
CLI_GOAL = 0.75

RAW_PROCESS = """
import threading
import mujoco
from mujoco.batch import Batch
from arm4dof.assets import load_model
{prelude}
model = load_model()
def lane(sizes):
    for size in sizes:
        batch = Batch(model, size, {nthread}, persistent=True)
        batch.bind("ctrl")[:] = 0.25 * model.actuator_ctrlrange[:, 1]
        for _ in range({steps}):
            batch.step(stage=mujoco.mjtStage.mjSTAGE_VEL)
threads = [threading.Thread(target=lane, args=(sizes,)) for sizes in {lanes!r}]
for t in threads:
    t.start()
for t in threads:
    t.join()
"""


#: What a raw process runs first to step with MuJoCo's timers stopped, as a rollout steps: the zero clock of
#: ``envs/core/_rollout.pyx`` installed through ctypes from the module's file, which is not imported.
STOP_TIMERS = """
import ctypes
_zero = ctypes.cast(ctypes.CDLL({library!r}).arm4dof_zero_clock, ctypes.c_void_p).value
_clock = ctypes.CFUNCTYPE(ctypes.c_double)(_zero)
mujoco.set_mjcb_time(_clock)
"""


def raw_command(lanes: list[list[int]], nthread: int, steps: int, stopped: bool = False) -> list[str]:
    """A raw process stepping ``lanes`` (one thread each, its batches one after another), with MuJoCo's timers
    stopped or as MuJoCo ships them."""
    prelude = STOP_TIMERS.format(library=CLOCK_LIBRARY) if stopped else ""
    return [sys.executable, "-c", RAW_PROCESS.format(prelude=prelude, lanes=lanes, nthread=nthread, steps=steps)]


def time_process(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds of a new process running ``cmd``, from its start to its exit (it must succeed), and the
    CPU seconds of it and of every child it waited for."""
    start, cpu = time.perf_counter(), cpu_s(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=child_env())
    return time.perf_counter() - start, cpu_s(resource.RUSAGE_CHILDREN) - cpu


def time_cli(spec: Path, out: Path, workers: int) -> tuple[float, float, dict[str, float]]:
    """:func:`time_process` of ``arm4dof campaign SPEC --out OUT --workers N`` under the harness, and its phases
    (``bench_cli_costs.phases``: start, stepping, end [s])."""
    start = time.time()
    wall, cpu = time_process(harness_command(spec, out, "--workers", str(workers)))
    return wall, cpu, phases(out, start, time.time())


def warm_up(tmp: str, raw_cmds: tuple[list[str], ...], args: argparse.Namespace) -> None:
    """Run, untimed, each raw process's start and a small campaign of every case, so that the timed processes
    read cached bytecode (:mod:`child_env`)."""
    time_process(raw_cmds[2])  # a raw process's start alone: what every raw process imports
    for name, weights in cases(args.controllers):
        small = Path(tmp) / f"warm-{name}-{weights}.toml"
        small.write_text(spec_text(name, weights, 4 * args.workers, 10))
        time_cli(small, Path(tmp) / f"warm-{name}-{weights}", args.workers)


def write_spec(tmp: str, name: str, weights: str | None, args: argparse.Namespace) -> Path:
    """The campaign spec of one case: ``args.runs`` runs of the paper's example, no logs."""
    spec = Path(tmp) / f"{name}-{weights}.toml"
    spec.write_text(spec_text(name, weights, args.runs, args.steps))
    return spec


def print_cli_header(args: argparse.Namespace, chunk: int) -> None:
    """What ``--cli`` compares, and its table's head."""
    print(f"command line, end to end: {args.runs} runs x {args.steps} steps, {args.workers} workers, "
          f"chunks of {chunk}; raw: a process stepping the same chunks one after another, "
          f"Batch(N={chunk}, nthread={args.nthread}) each (one batch of all {args.runs} steps slower per arm); "
          f"same: a process stepping the campaign's own batches "
          f"(at most {BATCH_RUNS} arms, those of make_chunks and pieces), one thread per worker side by side, the "
          f"batches made inside the timed process as the campaign makes them; stopped: the same with MuJoCo's timers "
          f"stopped, as the campaign steps (like for like); each ratio against the raw runs on either side")
    print("CPU: user + system seconds of the process and of the children it waited for (the CLI's workers), "
          "cpu ratio = raw CPU / CLI CPU")
    print(bytecode_note())
    print(f"{'controller':<18} {'weights':<8} {'raw s':>7} {'same s':>7} {'stop s':>7} {'CLI s':>7} {'ratio':>6} "
          f"{'same':>6} {'stopped':>8} {'CLI cpu':>8} {'cpu':>6} {'cpu stop':>8}  "
          "per repeat (ratio, stopped, cpu stop)")


def measure_cli(args: argparse.Namespace) -> None:
    """``arm4dof campaign`` end to end against raw processes, in turns; prints two lines per case and a verdict."""
    chunk = DEFAULT_CHUNK_RUNS
    chunks = [[min(chunk, args.runs - start) for start in range(0, args.runs, chunk)]]  # one lane, one after another
    same_lanes = campaign_batches(args.runs, args.workers)
    raw_cmds = (raw_command(chunks, args.nthread, args.steps), raw_command(same_lanes, 1, args.steps),
                raw_command([], 1, 0, stopped=True),  # the start alone
                raw_command(same_lanes, 1, args.steps, stopped=True))
    print_cli_header(args, chunk)
    judged: list[tuple[float, float, str]] = []  # (median wall-time ratios to raw and to stopped, case)
    with tempfile.TemporaryDirectory() as tmp:
        warm_up(tmp, raw_cmds, args)
        before = [time_process(cmd) for cmd in raw_cmds]
        for k, (name, weights) in enumerate(cases(args.controllers)):
            spec = write_spec(tmp, name, weights, args)
            rows: dict[str, list] = {key: [] for key in ("raw", "same", "raw_start", "stopped", "cli", "raw_cpu",
                                                         "same_cpu", "stopped_cpu", "cli_cpu", "phases")}
            for r in range(args.repeats):
                cli = time_cli(spec, Path(tmp) / f"out-{k}-{r}", args.workers)
                after = [time_process(cmd) for cmd in raw_cmds]
                for key, i, j in (("raw", 0, 0), ("same", 1, 0), ("raw_start", 2, 0), ("stopped", 3, 0),
                                  ("raw_cpu", 0, 1), ("same_cpu", 1, 1), ("stopped_cpu", 3, 1)):
                    rows[key].append(0.5 * (before[i][j] + after[i][j]))
                rows["cli"].append(cli[0])
                rows["cli_cpu"].append(cli[1])
                rows["phases"].append(cli[2])
                before = after
            judged.append((*print_cli_case(name, weights, rows), f"{name}{', ' + weights if weights else ''}"))
    for k, against in ((0, "the raw processes (MuJoCo as it ships)"),
                       (1, "the raw processes of the same batches with the timers stopped (like for like)")):
        worst = min(judged, key=lambda j: j[k])
        print(f"verdict: against {against}, the command line's slowest case ({worst[2]}) runs at {worst[k]:.2f}: it "
              f"{'meets' if worst[k] >= CLI_GOAL else 'misses'} the {CLI_GOAL:.0%} goal for the cases run")


def stepping_need(rows: dict[str, list]) -> dict[str, float]:
    """Medians of the CLI's phases and of the raw processes' start, the stepping's speed against raw's (``stopped``:
    the same batches, timers stopped, as the CLI steps them), the ratio
    the CLI would reach with raw's stepping (``ceiling``), and the speed :data:`CLI_GOAL` needs (``need``; inf
    when its start and end alone exceed raw / goal). Speed, ceiling and need are NaN without phases or when raw's
    stepping (raw less raw's start) is not > 0 s, as on runs too short to time it."""
    med = {key: float(np.median([p[key] for p in rows["phases"]])) for key in ("start", "stepping", "end")}
    raw, raw_start = float(np.median(rows["stopped"])), float(np.median(rows["raw_start"]))
    raw_stepping = raw - raw_start
    allowed = raw / CLI_GOAL - med["start"] - med["end"]
    n = {**med, "raw_start": raw_start, "raw_stepping": raw_stepping, "speed": raw_stepping / med["stepping"],
         "ceiling": raw / (med["start"] + raw_stepping + med["end"]),
         "need": raw_stepping / allowed if allowed > 0 else float("inf")}
    if not raw_stepping > 0 or any(np.isnan(list(med.values()))):
        n.update(speed=float("nan"), ceiling=float("nan"), need=float("nan"))
    return n


def print_cli_case(name: str, weights: str | None, rows: dict[str, list]) -> tuple[float, float]:
    """One case of ``--cli``'s table: medians of the times and of the per-repeat ratios, the ratios, then the
    phases and :func:`stepping_need`; returns the median wall-time ratios to ``raw`` and to ``stopped``."""
    def ratios(raw: str, cli: str) -> list[float]:
        return [a / b for a, b in zip(rows[raw], rows[cli])]

    wall, same, stopped = ratios("raw", "cli"), ratios("same", "cli"), ratios("stopped", "cli")
    cpu, cpu_stopped = ratios("raw_cpu", "cli_cpu"), ratios("stopped_cpu", "cli_cpu")
    print(f"{name:<18} {weights or '-':<8} {np.median(rows['raw']):>7.2f} {np.median(rows['same']):>7.2f} "
          f"{np.median(rows['stopped']):>7.2f} {np.median(rows['cli']):>7.2f} {np.median(wall):>6.2f} "
          f"{np.median(same):>6.2f} {np.median(stopped):>8.2f} {np.median(rows['cli_cpu']):>8.2f} "
          f"{np.median(cpu):>6.2f} {np.median(cpu_stopped):>8.2f}  {np.round(wall, 2).tolist()} "
          f"{np.round(stopped, 2).tolist()} {np.round(cpu_stopped, 2).tolist()}")
    print_need(stepping_need(rows))
    return float(np.median(wall)), float(np.median(stopped))


def print_need(n: dict[str, float]) -> None:
    """The phases line of a case: :func:`stepping_need`'s numbers, in words."""
    if np.isnan(n["start"]):
        print("  phases: none (no chunk went to a worker process, as with --workers 0)")
        return
    line = (f"  phases [s]: CLI start {n['start']:.2f} (raw processes' start {n['raw_start']:.2f}), stepping "
            f"{n['stepping']:.2f}, end {n['end']:.2f}; raw stepping, timers stopped, {n['raw_stepping']:.2f} s")
    if np.isnan(n["need"]):
        print(f"{line}: too short to compare")
        return
    goal = (f"the {CLI_GOAL:.0%} goal is out of reach whatever the stepping" if n["need"] == float("inf")
            else f"the {CLI_GOAL:.0%} goal needs the stepping at {n['need']:.2f} of raw speed")
    print(f"{line}, so the CLI steps at {n['speed']:.2f} of raw speed; ceiling {n['ceiling']:.2f}; {goal}")
