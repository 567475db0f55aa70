"""Median microseconds per control step of each controller: one simulation and a batch of 1024.

    python benchmarks/bench_controllers.py [--repeats 7] [--steps 200] [--batch 1024]

A control step is the rollout's ``control()``: the State build, the divergence test, the
reference, the controller (criterion, eq 53, motor inversion) and the write of the
voltages, the same code as ``arm4dof run`` (single: a ``DataStepper``) and campaigns
(batch: a ``BatchStepper``). Physics stepping (``advance``) is excluded; the state is
advanced between timed calls so the numbers are from a live reach, not one frozen state.
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import mujoco
import numpy as np

from arm4dof import controllers
from arm4dof.assets import load_model
from arm4dof.controllers.robot import Robot
from arm4dof.envs.core import BatchStepper, DataStepper, ReachTask, Rollout


def time_control(robot: Robot, name: str, *, batch: int, steps: int, repeats: int) -> np.ndarray:
    """µs per control step of the whole batch (a DataStepper for batch 1), one median per repeat."""
    out = np.empty(repeats)
    for r in range(repeats):
        stepper = DataStepper(robot.model, robot) if batch == 1 else BatchStepper(robot.model, batch, nthread=2,
                                                                                  robot=robot)
        task = ReachTask(timestep_s=robot.model.opt.timestep, batch_size=batch)
        rollout = Rollout(stepper, task, controllers.make(name, robot))
        rollout.start()
        per = np.empty(steps)
        for k in range(steps):
            t0 = time.perf_counter()
            rollout.control()
            per[k] = time.perf_counter() - t0
            rollout.advance()
        out[r] = np.median(per) * 1e6
    return out


def main() -> int:
    """Parse options, time every controller and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=7)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--batch-steps", type=int, default=20)
    parser.add_argument("--batch", type=int, default=1024)
    args = parser.parse_args()
    robot = Robot(load_model())
    print(f"mujoco {mujoco.__version__}, numpy {np.__version__}, python {platform.python_version()}, "
          f"{platform.machine()}; medians over {args.repeats} repeats")
    print(f"{'controller':<18} {'single µs/step':>15} {f'batch {args.batch} µs/step':>20} {'batch µs/sim':>13}")
    for name in sorted(controllers.CONTROLLERS):
        single = np.median(time_control(robot, name, batch=1, steps=args.steps, repeats=args.repeats))
        whole = np.median(time_control(robot, name, batch=args.batch, steps=args.batch_steps, repeats=args.repeats))
        print(f"{name:<18} {single:>15.1f} {whole:>20.1f} {whole / args.batch:>13.2f}")
    return 0


if __name__ == "__main__":
    from anchors import print_anchors  # the same run's anchors: benchmarks/anchors.py

    status = main()
    print_anchors()
    sys.exit(status)
