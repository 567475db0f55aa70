"""What compiling costs a fresh clone: each command's first run (cold) against its second (warm), and the build.

    python benchmarks/bench_compile.py [--tree DIR[@KEY=VALUE,...] ...] [--repeats 2] [--commands NAME ...] [--list]

Each package tree (default: the one this script belongs to; give several, e.g. a checkout of
main and this one, for a before/after side by side: their runs are interleaved) is copied as
a fresh clone has it (the files ``git ls-files`` lists, so no ``__pycache__``, no cached
kernels and no built extensions) into a temporary directory (``DIR@KEY=VALUE`` runs that tree with
the variable set, e.g. ``DIR@NUMBA_OPT=0``). A tree with a ``setup.py`` then has its kernels
compiled there as an install does (``setup.py build_ext --inplace``: the build columns), and each
command runs there as a new process: first cold (a tree with numba kernels compiles every kernel
the command reaches and writes numba's cache, and Python writes the bytecode: :mod:`child_env`), then warm
(the same command again). The extra
first-run cost is cold minus warm, a median over ``--repeats`` fresh copies. The anchors of
``benchmarks/anchors.py`` are measured in this process before and after the figures. ``--list``
adds, per tree and command, numba's compile events of one cold run (CPU seconds of the compiling
thread per compiled signature, nested compiles included in their caller's time; CPU time, unlike
wall time, hardly changes when other processes load the machine).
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

from anchors import print_anchors  # benchmarks/anchors.py, the same run's anchors
from child_env import bytecode_note, child_env

HERE = Path(__file__).resolve().parent.parent
COMMANDS = {
    "run velocity": ["run", "--controller", "velocity", "--duration-s", "1"],
    "run energy": ["run", "--controller", "energy", "--duration-s", "1"],
    "paper --no-video": ["paper", "--no-video"],
    "paper": ["paper"],
}

#: Runs the CLI in a child process with numba's compile events recorded; prints them as one JSON line.
_LISTING = """
import json, sys, time
try:
    from numba.core import event
except ImportError:  # a tree without numba kernels, in an environment without numba
    print("COMPILES []")
    raise SystemExit(0)

class Listener(event.Listener):  # CPU seconds of this thread: steadier than wall time on a loaded machine
    def __init__(self):
        self.rows, self.starts = [], {}
    def on_start(self, ev):
        self.starts[id(ev.data["dispatcher"]), str(ev.data.get("args"))] = time.thread_time()
    def on_end(self, ev):
        func, args = ev.data["dispatcher"], str(ev.data.get("args"))
        start, end = self.starts.pop((id(func), args)), time.thread_time()
        self.rows.append((end - start, func.py_func.__module__ + "." + func.py_func.__qualname__, args, start, end))

listener = Listener()
event.register("numba:compile", listener)
from arm4dof.experiments.cli import main
try:
    main(sys.argv[1:])
except SystemExit:
    pass
print("COMPILES " + json.dumps(listener.rows))
"""


def fresh_copy(tree: Path, root: Path) -> tuple[Path, float, float]:
    """Copy the files git tracks in ``tree`` to ``root/arm4dof`` and build its compiled kernels there as an
    install does (``setup.py build_ext --inplace``, when the tree has a setup.py); return ``root`` (the
    PYTHONPATH) and the build's wall and CPU seconds (0 for a tree without a build step)."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=tree, check=True, capture_output=True).stdout
    dest = root / "arm4dof"
    for name in files.decode().split("\0"):
        if name and (tree / name).is_file():
            (dest / name).parent.mkdir(parents=True, exist_ok=True)
            (dest / name).write_bytes((tree / name).read_bytes())
    if not (dest / "setup.py").is_file():
        return root, 0.0, 0.0
    wall, cpu, _ = _child(root, ["setup.py", "build_ext", "--inplace", "-q"], dest, {})
    return root, wall, cpu


def parse_tree(text: str) -> tuple[Path, dict[str, str]]:
    """``DIR`` or ``DIR@KEY=VALUE,...``: a tree and the environment variables its runs get."""
    path, _, assignments = text.partition("@")
    env = dict(item.split("=", 1) for item in assignments.split(",") if "=" in item)
    if assignments and len(env) != len(assignments.split(",")):
        raise argparse.ArgumentTypeError(f"expected DIR@KEY=VALUE,..., got {text!r}")
    return Path(path), env


def _child(pythonpath: Path, argv: list[str], cwd: Path, extra_env: dict[str, str]) -> tuple[float, float, str]:
    """Wall and CPU (user + system, waited-for children included) seconds and stdout of ``python ARGV``
    in a new process; exits naming the failure. CPU time is the steadier figure on a loaded machine."""
    env = {k: v for k, v in child_env().items() if not k.startswith(("NUMBA_", "ARM4DOF_"))}
    env.update(extra_env, PYTHONPATH=str(pythonpath))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    proc = subprocess.run([sys.executable, *argv], cwd=cwd, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if proc.returncode != 0:
        raise SystemExit(f"{' '.join(argv)} failed ({proc.returncode}):\n{proc.stderr[-2000:]}")
    return wall, after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime, proc.stdout


def cold_warm(tree: tuple[Path, dict[str, str]], args: list[str]) -> tuple[float, ...]:
    """Wall and CPU seconds of ``arm4dof ARGS`` on a fresh copy of ``tree``: cold wall, warm wall,
    cold CPU, warm CPU, then the install-time build's wall and CPU seconds."""
    with tempfile.TemporaryDirectory(prefix="arm4dof-fresh-") as tmp:
        root, build_wall, build_cpu = fresh_copy(tree[0], Path(tmp))
        cwd = Path(tmp) / "cwd"
        cwd.mkdir()
        argv = ["-m", "arm4dof.experiments", *args]
        cold, warm = _child(root, argv, cwd, tree[1]), _child(root, argv, cwd, tree[1])
        return cold[0], warm[0], cold[1], warm[1], build_wall, build_cpu


def compile_listing(tree: tuple[Path, dict[str, str]], args: list[str]) -> list[tuple[float, str, str, float, float]]:
    """numba's compiles in one cold ``arm4dof ARGS`` process on a fresh copy:
    (seconds, function, signature, start, end), longest first."""
    with tempfile.TemporaryDirectory(prefix="arm4dof-fresh-") as tmp:
        root = fresh_copy(tree[0], Path(tmp))[0]
        cwd = Path(tmp) / "cwd"
        cwd.mkdir()
        out = _child(root, ["-c", _LISTING, *args], cwd, tree[1])[2]
    line = next(row for row in out.splitlines() if row.startswith("COMPILES "))
    return sorted((tuple(row) for row in json.loads(line[len("COMPILES "):])), reverse=True)


def compile_wall(rows: list[tuple[float, str, str, float, float]]) -> float:
    """CPU seconds spent compiling: the union of the compile intervals (a nested compile counts once)."""
    total, reach = 0.0, float("-inf")
    for start, end in sorted((row[3], row[4]) for row in rows):
        if end > reach:
            total += end - max(start, reach)
            reach = end
    return total


def label(tree: tuple[Path, dict[str, str]]) -> str:
    """A tree's name in the tables: its last path parts and its variables."""
    extra = ",".join(f"{k}={v}" for k, v in tree[1].items())
    return (str(tree[0])[-30 + len(extra) + 1:] + "@" + extra) if extra else str(tree[0])[-30:]


def print_listing(trees: list[tuple[Path, dict[str, str]]], names: list[str]) -> None:
    """The compile events of one cold run per tree and command, user kernels first."""
    for name in names:
        for tree in trees:
            rows = compile_listing(tree, COMMANDS[name])
            own = [r for r in rows if r[1].startswith("arm4dof.")]
            print(f"\n{name} on {label(tree)}: {len(own)} arm4dof kernel compiles ({len(rows)} with numba's own), "
                  f"{compile_wall(rows):.2f} CPU s compiling (nested compiles count in their caller's time too)")
            for seconds, func, sig, *_ in own:
                print(f"  {seconds:6.3f}  {func.removeprefix('arm4dof.')}  {sig[:90]}")


def main() -> int:
    """Copy the trees, time each command cold and warm, print the table with the raw anchors."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--tree", type=parse_tree, nargs="+", default=[(HERE, {})], metavar="DIR[@KEY=VALUE,...]",
                        help="git trees of the package to copy (default: this one), each with environment "
                             "variables for its runs (e.g. DIR@NUMBA_OPT=0); several are interleaved")
    parser.add_argument("--repeats", type=int, default=2,
                        help="fresh copies per command and tree (median); 0 with --list: the listing only")
    parser.add_argument("--commands", nargs="+", choices=list(COMMANDS), default=list(COMMANDS),
                        help="commands to time (default: all)")
    parser.add_argument("--list", action="store_true", help="also list numba's compiles of one cold run")
    args = parser.parse_args()
    if args.repeats < (0 if args.list else 1):
        parser.error("--repeats must be at least 1 (or 0 with --list)")
    print_anchors()  # the load drifts over a long run: anchors on both sides of the figures
    if args.repeats:
        print(bytecode_note("the cold run"))
        print(f"medians over {args.repeats} fresh copies; extra = cold - warm, wall and CPU (user + system)\n"
              f"{'command':<18} {'tree':<30} {'cold [s]':>9} {'warm [s]':>9} {'extra [s]':>10} "
              f"{'CPU cold':>9} {'CPU warm':>9} {'CPU extra':>10} {'build [s]':>10} {'build CPU':>10}")
    for name in args.commands if args.repeats else ():
        times = [(tree, []) for tree in args.tree]
        for _ in range(args.repeats):
            for tree, rows in times:
                rows.append(cold_warm(tree, COMMANDS[name]))
        for tree, rows in times:
            c, w, cc, cw, bw, bc = (statistics.median(column) for column in zip(*rows))
            extra = statistics.median(r[0] - r[1] for r in rows)
            cpu_extra = statistics.median(r[2] - r[3] for r in rows)
            print(f"{name:<18} {label(tree):<30} {c:>9.2f} {w:>9.2f} {extra:>10.2f} {cc:>9.2f} {cw:>9.2f} "
                  f"{cpu_extra:>10.2f} {bw:>10.2f} {bc:>10.2f}", flush=True)
    if args.list:
        print_listing(args.tree, args.commands)
    print_anchors()
    return 0


if __name__ == "__main__":
    sys.exit(main())
