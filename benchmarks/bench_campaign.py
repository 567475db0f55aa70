"""Campaign throughput against raw ``Batch.step``, measured side by side in one run.

    python benchmarks/bench_campaign.py [--runs 1024] [--steps 1000] [--repeats 3] [--nthread 2]

* raw: ``Batch(model, N, nthread, persistent=True)``, constant controls, ``steps`` calls of
  ``Batch.step(stage=mjSTAGE_VEL)``: the ceiling, in arm-steps/s;
* campaign: ``run_chunk`` on N runs of the paper's example (T = steps h) per controller,
  everything included (model, initial states, metrics; two overlapped halves, as a
  campaign runs a chunk): arm-steps/s, runs/s, wall s and the ratio to raw.

The paper's example (section 4) is the velocity criterion, eq 98, with W of eq 97; it is
timed with both weights, ``model`` and ``paper``, and the goal of issue 6 section 4 (at
least 70% of raw) is judged on it. Raw and each case alternate inside every repeat, so
machine noise hits them alike; the figures are medians over the repeats, and each ratio
is the median of the per-repeat ratios to the raw run timed just before. ``--single`` adds
the single-simulation and per-sim batch µs/step table of ``bench_controllers.py``.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time
from pathlib import Path

import mujoco
import numpy as np
from mujoco.batch import Batch

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # run from a checkout without install

import controllers  # noqa: E402
from assets import load_model  # noqa: E402
from experiments.campaign.batch_runner import run_chunk  # noqa: E402
from experiments.campaign.runspec import RunSpec  # noqa: E402


def time_raw(n: int, steps: int, nthread: int) -> float:
    """Seconds for ``steps`` raw batch steps of ``n`` arms at constant voltages."""
    model = load_model()
    batch = Batch(model, n, nthread, persistent=True)
    ctrl = batch.bind("ctrl")
    ctrl[:] = 0.25 * model.actuator_ctrlrange[:, 1]
    batch.step(stage=mujoco.mjtStage.mjSTAGE_VEL)
    start = time.perf_counter()
    for _ in range(steps):
        batch.step(stage=mujoco.mjtStage.mjSTAGE_VEL)
    return time.perf_counter() - start


#: Fraction of raw ``Batch.step`` throughput the campaign must reach (issue 6, section 4).
GOAL = 0.7


def time_campaign(name: str, weights: str | None, n: int, steps: int, nthread: int) -> float:
    """Seconds for ``run_chunk`` on ``n`` runs of the paper's example lasting ``steps`` steps."""
    h = load_model().opt.timestep
    runs = [RunSpec(run_id=f"{name}-{i}", controller=name, weights=weights, duration_s=steps * h)
            for i in range(n)]
    start = time.perf_counter()
    rows = run_chunk(runs, nthread=nthread)
    elapsed = time.perf_counter() - start
    assert len(rows) == n and not any(r["diverged"] for r in rows)
    return elapsed


def cases() -> list[tuple[str, str | None]]:
    """(controller, weights): the paper's example with both weights first, then the rest."""
    rest = [(name, None) for name in sorted(controllers.CONTROLLERS) if name != "velocity"]
    return [("velocity", "paper"), ("velocity", "model"), *rest]


def campaign_table(args: argparse.Namespace) -> None:
    """Print raw and per-controller campaign throughput with their ratio, and the verdict."""
    todo = cases()
    raw, camp, ratio = [], {c: [] for c in todo}, {c: [] for c in todo}
    for _ in range(args.repeats):
        for case in todo:  # raw before every case: same conditions, side by side
            raw.append(time_raw(args.runs, args.steps, args.nthread))
            camp[case].append(time_campaign(*case, args.runs, args.steps, args.nthread))
            ratio[case].append(raw[-1] / camp[case][-1])
    arm_steps = args.runs * args.steps
    raw_s = float(np.median(raw))
    print(f"raw Batch.step   N={args.runs}, {args.steps} steps, nthread={args.nthread}, constant controls: "
          f"{raw_s:.3f} s, {arm_steps / raw_s / 1e6:.3f} M arm-steps/s (median of {len(raw)})")
    print(f"{'controller':<18} {'weights':<8} {'wall s':>8} {'M arm-steps/s':>14} {'runs/s':>8} {'ratio':>6}")
    for case in todo:
        wall = float(np.median(camp[case]))
        print(f"{case[0]:<18} {case[1] or '-':<8} {wall:>8.3f} {arm_steps / wall / 1e6:>14.3f} "
              f"{args.runs / wall:>8.0f} {np.median(ratio[case]):>6.2f}")
    worst = min(float(np.median(ratio[c])) for c in todo if c[0] == "velocity")
    verdict = "meets" if worst >= GOAL else "misses"
    print(f"verdict: the paper's example (velocity, weights paper and model) runs at {worst:.2f} of raw "
          f"(worse of the two), {verdict} the {GOAL:.0%} goal")


def main() -> int:
    """Parse options and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=int, default=1024)
    parser.add_argument("--steps", type=int, default=1000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--nthread", type=int, default=2)
    parser.add_argument("--single", action="store_true", help="also the µs/step table of bench_controllers")
    args = parser.parse_args()
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}, python {platform.python_version()}, "
          f"{platform.machine()}; medians over {args.repeats} repeats")
    campaign_table(args)
    if args.single:
        from bench_controllers import main as controllers_main  # noqa: PLC0415

        sys.argv = sys.argv[:1]
        controllers_main()
    return 0


if __name__ == "__main__":
    sys.exit(main())
