"""Raw ``mj_step`` cost on the shipped arm: median and IQR of microseconds per step.

    python benchmarks/bench_step.py [--repeats 21] [--steps 10000]

Each repeat resets the data, sets constant motor voltages (so the dcmotor
current dynamics run) and times ``steps`` calls of ``mj_step`` with
``time.perf_counter``. Prints the median and interquartile range over repeats.
"""

from __future__ import annotations

import argparse
import platform
import sys

import mujoco
import numpy as np


from anchors import mj_step_repeats as time_steps_us
from arm4dof.assets import load_model


def main() -> int:
    """Parse options, run the benchmark and print its numbers."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=21)
    parser.add_argument("--steps", type=int, default=10_000)
    args = parser.parse_args()
    model = load_model()
    us = time_steps_us(model, steps=args.steps, repeats=args.repeats)
    q1, med, q3 = np.percentile(us, [25, 50, 75])
    print(f"mujoco {mujoco.__version__}, python {platform.python_version()}, {platform.machine()}")
    print(f"model arm4dof: nv={model.nv}, nu={model.nu}, na={model.na}, "
          f"integrator={mujoco.mjtIntegrator(model.opt.integrator).name}")
    print(f"{args.repeats} repeats x {args.steps} steps")
    print(f"mj_step median {med:.3f} us/step, IQR {q3 - q1:.3f} us (q1 {q1:.3f}, q3 {q3:.3f})")
    return 0


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    status = main()
    print_anchors()
    sys.exit(status)
