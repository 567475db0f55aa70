"""The fixed costs of ``arm4dof campaign`` in its own process: what is not the workers' stepping.

    python benchmarks/bench_cli_costs.py [--runs 2048] [--steps 1000] [--repeats 4] [--base-pkg DIR]

Each repeat runs ``python -m arm4dof.experiments campaign SPEC --out NEWDIR`` (the spec: ``--runs`` runs of
the paper's example under the velocity criterion, ``mcap = 0``) in a new process, whose command line is the
checkout's own ``__main__``, and reads from the process, through a small harness (``HARNESS``) that patches
nothing the campaign computes, when the first chunk was submitted to the workers and when the last part was
written. Each checkout runs once untimed first, so that the timed runs read cached bytecode (:mod:`child_env`).
It prints, as medians over the repeats [s]:

* ``start``: process start to the first chunk submitted (interpreter, imports, spec, provenance, warm-up);
* ``stepping``: first chunk submitted to last part written (the workers; not this script's subject);
* ``end``: last part written to the process's exit (reading the dataset, the report, the interpreter's exit);
* ``total`` and ``fixed`` = ``start`` + ``end``.

With ``--base-pkg DIR`` (a directory whose ``arm4dof`` is another checkout, as ``bench_paper.py`` takes it) the
two checkouts run in turns, so that the machine's load hits both alike, and the ratios are printed.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from anchors import print_anchors
from arm4dof.assets import load_model
from child_env import bytecode_note, child_env

#: Run in the timed process: notes the wall clock at the first submit and at each part written, then runs
#: the checkout's ``python -m arm4dof.experiments`` as that command would, and writes the notes to OUT.t.
HARNESS = """
import runpy, sys, time
import concurrent.futures.process as cfp
import arm4dof.experiments.campaign.dataset as ds
marks = {}
submit, write = cfp.ProcessPoolExecutor.submit, ds.RunDataset.write_chunk
def noted_submit(self, *a, **k):
    marks.setdefault("submit", time.time())
    return submit(self, *a, **k)
def noted_write(self, *a, **k):
    part = write(self, *a, **k)
    marks["written"] = time.time()
    return part
cfp.ProcessPoolExecutor.submit, ds.RunDataset.write_chunk = noted_submit, noted_write
out = sys.argv[2]
sys.argv = ["arm4dof", "campaign", sys.argv[1], "--out", out, *sys.argv[3:]]
try:
    runpy.run_module("arm4dof.experiments", run_name="__main__", alter_sys=True)
finally:
    with open(out + ".t", "w") as f:
        f.write(f"{marks.get('submit', 0.0)} {marks.get('written', 0.0)}")
"""


def spec_text(controller: str, weights: str | None, runs: int, steps: int) -> str:
    """The TOML spec these benchmarks time: ``runs`` runs of the paper's reach of ``steps`` timesteps under
    ``controller`` (with ``weights`` if given), seeds 0 .. runs - 1, no MCAP logs."""
    sweep = f'controller = "{controller}"\nduration_s = {steps * load_model().opt.timestep!r}\n'
    sweep += f'seed = {{ count = {runs} }}\n' + (f'weights = "{weights}"\n' if weights else "")
    return f'[campaign]\nname = "bench-cli"\nmcap = 0\n\n[sweep]\n{sweep}'


def harness_command(spec: Path, out: Path, *options: str) -> list[str]:
    """The command that runs ``arm4dof campaign SPEC --out OUT [options]`` under :data:`HARNESS` with this
    interpreter; :func:`phases` reads its marks afterwards."""
    return [sys.executable, "-c", HARNESS, str(spec), str(out), *options]


def phases(out: Path, start: float, end: float) -> dict[str, float]:
    """The phases [s] of a harnessed campaign into ``out`` that ran from ``start`` to ``end`` (``time.time()``);
    all but ``total`` NaN when the harness noted no submit or no part (no worker processes: ``--workers 0``)."""
    submitted, written = map(float, Path(f"{out}.t").read_text().split())
    if not (submitted and written):
        nan = float("nan")
        return {"start": nan, "stepping": nan, "end": nan, "total": end - start, "fixed": nan}
    return {"start": submitted - start, "stepping": written - submitted, "end": end - written,
            "total": end - start, "fixed": (submitted - start) + (end - written)}


def run_once(pkg: str | None, spec: Path, tmp: Path) -> dict[str, float]:
    """One campaign in a new process (``pkg`` first on ``PYTHONPATH``): its phases [s]."""
    out = Path(tempfile.mkdtemp(dir=tmp)) / "out"
    start = time.time()
    subprocess.run(harness_command(spec, out), env=child_env(pkg), check=True, stdout=subprocess.DEVNULL,
                   stderr=subprocess.DEVNULL)
    return phases(out, start, time.time())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=2048)
    parser.add_argument("--steps", type=int, default=1000, help="physics steps per run (1 ms each)")
    parser.add_argument("--repeats", type=int, default=4)
    parser.add_argument("--base-pkg", metavar="DIR", help="a directory whose arm4dof is the checkout to compare with")
    args = parser.parse_args()
    trees = {"this": None} if args.base_pkg is None else {"base": args.base_pkg, "this": None}
    with tempfile.TemporaryDirectory() as tmp:
        spec = Path(tmp) / "spec.toml"
        spec.write_text(spec_text("velocity", None, args.runs, args.steps))
        phases: dict[str, list[dict[str, float]]] = {name: [] for name in trees}
        for pkg in trees.values():  # warm-up, untimed: writes each checkout's bytecode
            run_once(pkg, spec, Path(tmp))
        for _ in range(args.repeats):
            for name, pkg in trees.items():
                phases[name].append(run_once(pkg, spec, Path(tmp)))
    print(f"arm4dof campaign, {args.runs} runs x {args.steps} steps, velocity; medians of {args.repeats} [s], "
          f"load average {os.getloadavg()[0]:.2f}")
    print(bytecode_note())
    print(f"{'checkout':<9}" + "".join(f"{k:>10}" for k in ("start", "stepping", "end", "fixed", "total")))
    median = {name: {k: statistics.median(p[k] for p in runs) for k in runs[0]} for name, runs in phases.items()}
    for name, m in median.items():
        print(f"{name:<9}" + "".join(f"{m[k]:>10.3f}" for k in ("start", "stepping", "end", "fixed", "total")))
    if "base" in median:
        print(f"{'this/base':<9}" + "".join(f"{median['this'][k] / median['base'][k]:>10.3f}"
                                             for k in ("start", "stepping", "end", "fixed", "total")))
    print_anchors()


if __name__ == "__main__":
    main()
