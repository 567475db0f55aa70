"""The energy criteria's compiled step alone: this tree's kernel against another revision's, in turns.

    python benchmarks/bench_energy_kernel.py [--base-rev 24d64d3] [--controllers energy,energy_regularised]
                                             [--repeats 25]

Builds ``controllers/_energy.pyx`` of ``--base-rev`` (with that revision's shared ``.pxd``) in a temporary
directory as a module of its own name, records the arguments of ``_energy.step`` in three sets of calls,

* ``step 200``: a batch as a campaign builds it, of 64 runs of the paper's example on one C thread (fixed here,
  whatever ``BATCH_RUNS`` is), 200 steps in, the call ``bench_glue.py --batch 64`` replays, repeated;
* ``run``: every third step of such a batch's whole 1000-step run, start noise 0.02 rad (the run's own mix
  of Q+, Q- and the kink);
* ``B = 1``: the paper's reach of one arm, every third step;

then times both kernels on the same calls in turns (µs per call, median and min of the rounds, and the median
of the rounds' ratios, which a changing load of the machine shifts least) and compares
their results on every call: the largest relative difference of a member's row (|new - base|_inf /
|base|_inf) of Q, qdd, the criterion and lambda^2, and the members whose case (Q+, Q-, kink) differs.
"""

from __future__ import annotations

import argparse
import ast
import importlib
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from anchors import print_anchors
from arm4dof import controllers
from arm4dof.assets.build import task_site
from arm4dof.controllers import _energy
from arm4dof.experiments.campaign.batch_runner import _rollout, scaled_model
from arm4dof.experiments.campaign.runspec import RunSpec
from bench_glue import batch, compiled_modules, record_calls

ROOT = Path(__file__).resolve().parent.parent
SHARED = ("_arrays.pxd", "_small.pxd", "_small_pinv.pxd")
KEYS = ("Q", "qdd", "criterion", "damping")
BUILD = """
import numpy
from Cython.Build import cythonize
from setuptools import Extension, setup
ext = Extension("{name}", ["{name}.pyx"], include_dirs=[numpy.get_include(), "."],
                define_macros=[("NPY_NO_DEPRECATED_API", "NPY_1_7_API_VERSION")])
setup(ext_modules=cythonize([ext], include_path=["."], quiet=True, compiler_directives={directives!r}))
"""


def build_base(rev: str, where: Path):
    """``controllers/_energy.pyx`` of git revision ``rev``, compiled in ``where`` with setup.py's directives."""
    name = "_energy_" + "".join(c for c in rev if c.isalnum())
    for file in SHARED:
        (where / file).write_bytes(_show(rev, f"controllers/{file}"))
    (where / f"{name}.pyx").write_bytes(_show(rev, "controllers/_energy.pyx"))
    (where / "build.py").write_text(BUILD.format(name=name, directives=_directives()))
    subprocess.run([sys.executable, "build.py", "build_ext", "--inplace", "-q"], cwd=where, check=True,
                   capture_output=True)
    sys.path.insert(0, str(where))
    return importlib.import_module(name)


def _directives() -> dict:
    """setup.py's Cython ``DIRECTIVES`` (read from its source: importing it would run the build)."""
    tree = ast.parse((ROOT / "setup.py").read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(getattr(t, "id", None) == "DIRECTIVES" for t in node.targets):
            return ast.literal_eval(node.value)
    raise SystemExit("setup.py has no DIRECTIVES")


def _show(rev: str, path: str) -> bytes:
    return subprocess.run(["git", "show", f"{rev}:{path}"], cwd=ROOT, check=True, capture_output=True).stdout


def _copied(args: tuple) -> tuple:
    return tuple(a.copy() if isinstance(a, np.ndarray) else a for a in args)


def _step_calls(rollout, steps: int, every: int) -> list[tuple]:
    """The arguments of ``_energy.step`` at every ``every``-th of ``steps`` control steps of ``rollout``."""
    out = []
    for k in range(steps):
        calls = record_calls(rollout.control, compiled_modules())
        if k % every == 0:
            out += [_copied(args) for fn, args, _ in calls if fn is _energy.step]
        rollout.advance()
    return out


def call_sets(name: str) -> dict[str, list[tuple]]:
    """The three sets of recorded calls (module docstring)."""
    at_200 = batch(name, None, 64)
    calls = record_calls(lambda: (at_200.control(), at_200.advance()), compiled_modules())
    sets = {"step 200": [_copied(a) for fn, a, _ in calls if fn is _energy.step] * 300}
    for label, size, noise in (("run", 64, 0.02), ("B = 1", 1, 0.0)):
        runs = [RunSpec(run_id=f"k-{i}", controller=name, duration_s=1.0, noise_rad=noise, seed=i) for i in range(size)]
        source = runs[0].model_source()
        model = scaled_model(1.0, source)
        rollout, _ = _rollout(model, controllers.Robot(model, site=task_site(model, source.site)), runs, 1, {})
        rollout.start()
        sets[label] = _step_calls(rollout, 1000, 3)
    return sets


def per_call_us(step, calls: list[tuple]) -> float:
    start = time.perf_counter()
    for args in calls:
        step(*args)
    return (time.perf_counter() - start) / len(calls) * 1e6


def differences(base, calls: list[tuple]) -> tuple[dict[str, float], int, np.ndarray]:
    """Largest relative row difference per output, members whose case differs, and the base's cases (+, -, kink)."""
    worst, mismatch, cases = dict.fromkeys(KEYS, 0.0), 0, np.zeros(3, dtype=int)
    for args in calls:
        want, got = base.step(*args), _energy.step(*args)
        for key, x, y in zip(KEYS, got[:4], want[:4]):
            x, y = x.reshape(len(x), -1), y.reshape(len(y), -1)
            num, den = np.abs(x - y).max(1), np.abs(y).max(1)
            rel = np.divide(num, den, out=np.where(num > 0, np.inf, 0.0), where=den > 0)
            worst[key] = max(worst[key], float(np.nanmax(rel, initial=0.0)))
        mismatch += int((got[4] != want[4]).sum())
        cases += [int((want[4] == c).sum()) for c in (1, -1, 0)]
    return worst, mismatch, cases


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base-rev", default="24d64d3", help="git revision whose kernel to compare with")
    parser.add_argument("--controllers", default="energy,energy_regularised")
    parser.add_argument("--repeats", type=int, default=25, help="rounds of timing, in turns")
    args = parser.parse_args()
    if args.repeats < 1:
        parser.error("--repeats must be >= 1")
    with tempfile.TemporaryDirectory() as tmp:
        base = build_base(args.base_rev, Path(tmp))
    print(f"_energy.step, µs per call: base = {args.base_rev}, new = this tree; medians (min) of {args.repeats} "
          "rounds in turns; base/new: the median of each round's ratio (a round times both within milliseconds)")
    for name in args.controllers.split(","):
        for label, calls in call_sets(name).items():
            times = {"base": [], "new": []}
            for _ in range(args.repeats):
                times["base"].append(per_call_us(base.step, calls))
                times["new"].append(per_call_us(_energy.step, calls))
            b, n = (statistics.median(times[k]) for k in ("base", "new"))
            paired = statistics.median(x / y for x, y in zip(times["base"], times["new"]))
            worst, mismatch, cases = differences(base, calls[:334])
            print(f"{name:<19} {label:<9} base {b:6.2f} ({min(times['base']):6.2f})  new {n:6.2f} "
                  f"({min(times['new']):6.2f})  base/new {paired:4.2f}   cases + {cases[0]} - {cases[1]} kink "
                  f"{cases[2]}; max rel. diff " + ", ".join(f"{k} {v:.1e}" for k, v in worst.items())
                  + f"; case differs {mismatch}", flush=True)
    print()
    print_anchors()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
