"""Wall time of ``arm4dof paper`` (warm, process start included), its phases, and the anchors.

    python benchmarks/bench_paper.py [--repeats 3] [--base-pkg DIR] [--no-video] [--workers N]

Each repeat runs the command line ``python -m arm4dof.experiments paper --json`` in a fresh
process into a temporary directory, after one untimed run (what a first run leaves behind is
then in place: warm, the bytecode included: :mod:`child_env`). With ``--base-pkg DIR`` (a directory
whose ``arm4dof`` is another checkout, say main before a change) its runs alternate with this checkout's, so
that both see the same
load of this shared machine. Prints the median and the spread of the wall times and the median
CPU time (user + system, the workers' included: on an idle machine of C cores the wall time is
at least CPU / C), the ratios base / this, when each phase of the last run ended (``phase_end_s``
of its JSON; the phases overlap in the worker processes) and :func:`anchors.print_anchors`.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from anchors import print_anchors
from child_env import bytecode_note, child_env

import arm4dof

def _pkg_dir() -> str:
    """The sys.path entry that imported ``arm4dof`` (a symlink's directory is kept as it is)."""
    here = Path(arm4dof.__file__).parent
    for entry in sys.path:
        if entry and (Path(entry) / "arm4dof").exists() and (Path(entry) / "arm4dof").resolve() == here.resolve():
            return entry
    return str(here.parent)


def _cpu_s() -> float:
    """User + system CPU time [s] of this process's waited-for children (and theirs)."""
    usage = resource.getrusage(resource.RUSAGE_CHILDREN)
    return usage.ru_utime + usage.ru_stime


def run_once(pkg: str, flags: list[str]) -> tuple[float, float, dict | None]:
    """Wall time [s] and CPU time [s] (its workers' included) of one ``arm4dof paper`` process importing
    ``arm4dof`` from ``pkg``, and its phases."""
    env = child_env(pkg)
    with tempfile.TemporaryDirectory(prefix="bench_paper_") as tmp:
        t0, cpu0 = time.perf_counter(), _cpu_s()
        proc = subprocess.run([sys.executable, "-m", "arm4dof.experiments", "paper", "--out", tmp, "--json", *flags],
                              env=env, capture_output=True, text=True, cwd=tmp)
        wall, cpu = time.perf_counter() - t0, _cpu_s() - cpu0
    if proc.returncode != 0:
        raise SystemExit(f"arm4dof paper from {pkg} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, cpu, json.loads(proc.stdout).get("phase_end_s")


def phase_cpu_s(out: Path) -> dict[str, float]:
    """CPU time [s] of each phase of the paper run, run one after another in this process (the
    figures a phase costs wherever it runs; ffmpeg's CPU included in the video's)."""
    from arm4dof.experiments import feedback_study, paper, paper_outputs

    def cpu() -> float:
        return time.process_time() + _cpu_s()

    spent: dict[str, float] = {}

    def phase(name: str, call):
        t0 = cpu()
        result = call()
        spent[name] = cpu() - t0
        return result

    import_cpu = subprocess.run([sys.executable, "-c", "import time; import arm4dof.experiments.cmd_paper; "
                                 "print(time.process_time())"], capture_output=True, text=True,
                                env=child_env(_pkg_dir()))
    spent["imports (a fresh process)"] = float(import_cpu.stdout.strip() or "nan")
    runs = phase("6 runs with their MCAP logs (10 Hz images)", lambda: paper.run_paper(mcap_dir=out))
    phase("6 runs without logs", lambda: paper.run_paper())
    phase("eq 50 check: the other S's run", lambda: paper.check_run("paper", 1.0, "consistent"))
    phase("open/closed-loop study (8 runs)", lambda: feedback_study.run_study(("velocity",)))
    phase("fig6_joints.png", lambda: paper_outputs.write_joint_figure(out, runs))
    phase("tip_path.png", lambda: paper_outputs.write_tip_figure(out, runs))
    phase("paper.mp4 (576 tiles, encoding)", lambda: paper_outputs.write_video(out, runs))
    return spent


def main() -> int:
    """Parse options, time the paper run (alternating with the base, if given) and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--base-pkg", metavar="DIR", help="a directory whose arm4dof is the checkout to compare with")
    parser.add_argument("--no-video", action="store_true", help="pass --no-video to both")
    parser.add_argument("--workers", type=int, help="pass --workers N to this checkout's runs")
    args = parser.parse_args()
    flags = ["--no-video"] if args.no_video else []
    cases = {"this": (_pkg_dir(), flags + ([f"--workers={args.workers}"] if args.workers else []))}
    if args.base_pkg:
        cases["base"] = (args.base_pkg, flags)
    walls: dict[str, list[float]] = {name: [] for name in cases}
    cpus: dict[str, list[float]] = {name: [] for name in cases}
    phases, load0 = None, os.getloadavg()[0]
    for name, (pkg, f) in cases.items():  # warm-up: write the bytecode, load the files
        run_once(pkg, f)
    for _ in range(args.repeats):
        for name, (pkg, f) in cases.items():
            wall, cpu, got = run_once(pkg, f)
            walls[name].append(wall)
            cpus[name].append(cpu)
            phases = got if name == "this" else phases
    print(f"arm4dof paper {' '.join(flags)}: warm, process start included, {args.repeats} repeats, "
          f"{os.cpu_count()} CPUs, load average {load0:.1f} before and {os.getloadavg()[0]:.1f} after")
    print(f"  {bytecode_note()}")
    for name, (pkg, _) in cases.items():
        w, c = walls[name], cpus[name]
        print(f"  {name:<5} wall {statistics.median(w):6.2f} s median (min {min(w):.2f}, max {max(w):.2f}), "
              f"CPU {statistics.median(c):6.2f} s median (workers included)   {pkg}")
        print(f"        each run in turn: wall {' '.join(f'{x:.2f}' for x in w)} s, CPU {' '.join(f'{x:.2f}' for x in c)} s")
    if args.base_pkg:
        print(f"  base / this: wall {statistics.median(walls['base']) / statistics.median(walls['this']):.2f}, "
              f"CPU {statistics.median(cpus['base']) / statistics.median(cpus['this']):.2f}")
    if phases:
        print("phases of this checkout's last run, ended at [s after the command started its work]:")
        for phase, t in phases.items():
            print(f"  {phase:<24} {t:6.2f}")
    with tempfile.TemporaryDirectory(prefix="bench_paper_") as tmp:
        spent = phase_cpu_s(Path(tmp))
    print(f"CPU time of each phase, one after another in one process (load average {os.getloadavg()[0]:.1f}):")
    for name, t in spent.items():
        print(f"  {name:<44} {t:6.2f} s")
    print_anchors()
    return 0


if __name__ == "__main__":
    sys.exit(main())
