"""Wall time of ``arm4dof paper`` (warm, process start included), its phases, and the anchors.

    python benchmarks/bench_paper.py [--repeats 3] [--base-pkg DIR] [--no-video] [--workers N]

Each repeat runs the command line ``python -m arm4dof.experiments paper --json`` in a fresh
process into a temporary directory, after one untimed run (numba's kernels are then compiled
and cached: warm). With ``--base-pkg DIR`` (a directory whose ``arm4dof`` is another checkout,
say main before a change) its runs alternate with this checkout's, so that both see the same
load of this shared machine. Prints the median and the spread of the wall times, the ratio
base / this, when each phase of the last run ended (``phase_end_s`` of its JSON; the phases
overlap in the worker processes) and :func:`anchors.print_anchors`.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from anchors import print_anchors

import arm4dof

def _pkg_dir() -> str:
    """The sys.path entry that imported ``arm4dof`` (a symlink's directory is kept as it is)."""
    here = Path(arm4dof.__file__).parent
    for entry in sys.path:
        if entry and (Path(entry) / "arm4dof").exists() and (Path(entry) / "arm4dof").resolve() == here.resolve():
            return entry
    return str(here.parent)


def run_once(pkg: str, flags: list[str]) -> tuple[float, dict | None]:
    """Wall time [s] of one ``arm4dof paper`` process importing ``arm4dof`` from ``pkg``, and its phases."""
    env = {**os.environ, "PYTHONPATH": pkg}
    with tempfile.TemporaryDirectory(prefix="bench_paper_") as tmp:
        t0 = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "arm4dof.experiments", "paper", "--out", tmp, "--json", *flags],
                              env=env, capture_output=True, text=True, cwd=tmp)
        wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"arm4dof paper from {pkg} failed ({proc.returncode}): {proc.stderr[-2000:]}")
    return wall, json.loads(proc.stdout).get("phase_end_s")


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
    phases = None
    for name, (pkg, f) in cases.items():  # warm-up: compile and cache the kernels, load the files
        run_once(pkg, f)
    for _ in range(args.repeats):
        for name, (pkg, f) in cases.items():
            wall, got = run_once(pkg, f)
            walls[name].append(wall)
            phases = got if name == "this" else phases
    print(f"arm4dof paper {' '.join(flags)}: wall time with process start, warm, {args.repeats} repeats, "
          f"{os.cpu_count()} CPUs, load {os.getloadavg()[0]:.1f}")
    for name, (pkg, _) in cases.items():
        w = walls[name]
        print(f"  {name:<5} {statistics.median(w):6.2f} s median (min {min(w):.2f}, max {max(w):.2f})   {pkg}")
    if args.base_pkg:
        print(f"  base / this = {statistics.median(walls['base']) / statistics.median(walls['this']):.2f}")
    if phases:
        print("phases of this checkout's last run, ended at [s after the command started its work]:")
        for phase, t in phases.items():
            print(f"  {phase:<24} {t:6.2f}")
    print_anchors()
    return 0


if __name__ == "__main__":
    sys.exit(main())
