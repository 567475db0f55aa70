"""``bench_campaign.py --cli``: the command line end to end against raw processes, in wall and CPU seconds.

``python -m arm4dof.experiments campaign SPEC --out DIR`` on N runs of the paper's example, in turns with two
raw processes (``python -c``: import mujoco and arm4dof's model, then make and step batches at constant
voltages): one stepping the campaign's chunks one after another, one stepping the campaign's own batches
(one thread per worker side by side). Every process pays its start; CPU seconds are those of each process
tree (``RUSAGE_CHILDREN``: the CLI's workers are waited for before it exits).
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

from arm4dof.assets import load_model
from arm4dof.experiments.campaign.batch_runner import BATCH_RUNS
from arm4dof.experiments.campaign.spec import DEFAULT_CHUNK_RUNS
from bench_campaign import campaign_batches, cases, cpu_s

RAW_PROCESS = """
import threading
import mujoco
from mujoco.batch import Batch
from arm4dof.assets import load_model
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


def time_process(cmd: list[str]) -> tuple[float, float]:
    """Wall seconds of a new process running ``cmd``, from its start to its exit (it must succeed), and the
    CPU seconds of it and of every child it waited for."""
    start, cpu = time.perf_counter(), cpu_s(resource.RUSAGE_CHILDREN)
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    return time.perf_counter() - start, cpu_s(resource.RUSAGE_CHILDREN) - cpu


def measure_cli(args: argparse.Namespace) -> None:
    """``arm4dof campaign`` end to end against two raw processes, in turns; prints one line per case."""
    chunk = DEFAULT_CHUNK_RUNS
    chunks = [[min(chunk, args.runs - start) for start in range(0, args.runs, chunk)]]  # one lane, one after another
    raw_cmds = ([sys.executable, "-c", RAW_PROCESS.format(lanes=chunks, nthread=args.nthread, steps=args.steps)],
                [sys.executable, "-c", RAW_PROCESS.format(lanes=campaign_batches(args.runs, args.workers), nthread=1,
                                                          steps=args.steps)])
    print(f"command line, end to end: {args.runs} runs x {args.steps} steps, {args.workers} workers, chunks of {chunk}; "
          f"raw: a process stepping the same chunks one after another, Batch(N={chunk}, nthread={args.nthread}) each "
          f"(one batch of all {args.runs} steps slower per arm); same: a process stepping the campaign's own batches "
          f"(at most {BATCH_RUNS} arms, those of make_chunks and pieces), one thread per worker side by side, the "
          f"batches made inside the timed process as the campaign makes them; each ratio against the raw runs on "
          f"either side")
    print("CPU: user + system seconds of the process and of the children it waited for (the CLI's workers), "
          "cpu ratio = raw CPU / CLI CPU")
    print(f"{'controller':<18} {'weights':<8} {'raw s':>7} {'same s':>7} {'CLI s':>7} {'ratio':>6} {'same':>6} "
          f"{'CLI cpu':>8} {'cpu':>6} {'cpu same':>8}  per repeat")
    with tempfile.TemporaryDirectory() as tmp:
        before = [time_process(cmd) for cmd in raw_cmds]
        for k, (name, weights) in enumerate(cases(args.controllers)):
            spec = Path(tmp) / f"{name}-{weights}.toml"
            sweep = f'controller = "{name}"\nduration_s = {args.steps * load_model().opt.timestep!r}\n'
            sweep += f'seed = {{ count = {args.runs} }}\n' + (f'weights = "{weights}"\n' if weights else "")
            spec.write_text(f'[campaign]\nname = "bench-cli"\nmcap = 0\n\n[sweep]\n{sweep}')
            rows: dict[str, list[float]] = {key: [] for key in ("raw", "same", "cli", "raw_cpu", "same_cpu", "cli_cpu")}
            for r in range(args.repeats):
                cli = time_process([sys.executable, "-m", "arm4dof.experiments", "campaign", str(spec), "--out",
                                    str(Path(tmp) / f"out-{k}-{r}"), "--workers", str(args.workers)])
                after = [time_process(cmd) for cmd in raw_cmds]
                for key, i, j in (("raw", 0, 0), ("same", 1, 0), ("raw_cpu", 0, 1), ("same_cpu", 1, 1)):
                    rows[key].append(0.5 * (before[i][j] + after[i][j]))
                rows["cli"].append(cli[0])
                rows["cli_cpu"].append(cli[1])
                before = after
            print_cli_case(name, weights, rows)


def print_cli_case(name: str, weights: str | None, rows: dict[str, list[float]]) -> None:
    """One line of ``--cli``'s table: medians of the times and of the per-repeat ratios, then the ratios."""
    def ratios(raw: str, cli: str) -> list[float]:
        return [a / b for a, b in zip(rows[raw], rows[cli])]

    wall, same, cpu, cpu_same = (ratios("raw", "cli"), ratios("same", "cli"), ratios("raw_cpu", "cli_cpu"),
                                 ratios("same_cpu", "cli_cpu"))
    print(f"{name:<18} {weights or '-':<8} {np.median(rows['raw']):>7.2f} {np.median(rows['same']):>7.2f} "
          f"{np.median(rows['cli']):>7.2f} {np.median(wall):>6.2f} {np.median(same):>6.2f} "
          f"{np.median(rows['cli_cpu']):>8.2f} {np.median(cpu):>6.2f} {np.median(cpu_same):>8.2f}  "
          f"{np.round(wall, 2).tolist()} {np.round(same, 2).tolist()} cpu {np.round(cpu_same, 2).tolist()}")
